"""A user's Mitsuba XML scene (``--scene-file``) behind the same interface as a built-in Scene.

``load_scene_file(path, roughness=None)`` reads, parses and loads the file
once, checks that it has a perspective sensor and at least one glossy surface
(roughconductor, roughplastic, conductor, plastic, principled with roughness
<= 0.5, also inside ``twosided``), that the values it sets are bounded like the CLI's (every
glossy BSDF's GGX alpha finite and in [0, 1], as ``--roughness``; a valid camera: a finite field of
view in (0, 180) degrees), that it and every file it names are regular files (read with bounds,
:mod:`harness.io.bounded`), and raises HarnessError with a clear message naming the file, the BSDF
and the value otherwise -- before anything is written anywhere.

Per render the XML is edited (ElementTree) before Mitsuba loads it:

* the first sensor's film gets the requested width and height, a box
  reconstruction filter and no crop window (the CLI resolution overrides the
  file's film size); any further sensors are dropped;
* with a roughness override, every glossy BSDF element gets GGX ``alpha`` =
  roughness (principled: ``roughness = sqrt(alpha)``, since its alpha is
  roughness squared); smooth ``conductor``/``plastic`` become their rough
  counterparts when the override is > 0 and rough ones become smooth at 0, so
  the override reaches every glossy surface. Editing the XML, rather than
  ``mi.traverse`` parameters after loading, lets Mitsuba build everything that
  depends on alpha (roughplastic's precomputed tables) from the start. The
  resulting alphas are read back with ``mi.traverse`` and checked.

Without an override (``roughness`` None, ``--roughness scene``) every BSDF is loaded as the file has
it: a textured alpha (roughconductor's ``alpha``, ``alpha_u``/``alpha_v``; principled's
``roughness``) reaches ``Frame.roughness`` texel by texel (:mod:`harness.frames.gbuffer` reads it per
hit with ``eval_attribute_1``; an anisotropic alpha as the isotropic sqrt(alpha_u alpha_v), which is
what the methods trace). A texture on a BSDF that takes a constant alpha only (``roughplastic``:
Mitsuba's "wrong type (expected float, got object)") is an error naming the plugin, its id and
``TEXTURED_ALPHA_TYPES``.

Limitations (reported in ``warnings``): BSDFs inside ``<include>`` files are
not overridden; Mitsuba 3.9.1's ``principled`` ignores BSDF lobe masks, so
on principled pixels the references include its diffuse lobe. An environment
emitter (``envmap``, ``constant``) lights the colour buffer and is in the reference reflection:
a reflected ray that leaves the scene sees it (:mod:`harness.frames.integrators`).
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import stat
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from harness.errors import HarnessError
from harness.frames.backend import init_backend
from harness.io.bounded import LIMITS, read_bytes

__all__ = ["FileScene", "load_scene_file", "GLOSSY_TYPES", "PRINCIPLED_MAX_ROUGHNESS", "TEXTURED_ALPHA_TYPES"]

FILE_SCENE_VERSION = "scene-file-1"
GLOSSY_TYPES = ("roughconductor", "roughplastic", "conductor", "plastic", "principled")
PRINCIPLED_MAX_ROUGHNESS = 0.5
_ROUGH_OF = {"conductor": "roughconductor", "plastic": "roughplastic"}
_SMOOTH_OF = {v: k for k, v in _ROUGH_OF.items()}
_ALPHA_NAMES = ("alpha", "alpha_u", "alpha_v", "distribution", "sample_visible")
_CROP_NAMES = ("crop_offset_x", "crop_offset_y", "crop_width", "crop_height")
#: The glossy plugins whose GGX roughness may be a texture (roughconductor: alpha, alpha_u, alpha_v;
#: principled: roughness); roughplastic, like the smooth plugins, takes a constant only.
TEXTURED_ALPHA_TYPES = ("roughconductor", "principled")
_ROUGHNESS_NAMES = ("alpha", "alpha_u", "alpha_v", "roughness")


def _named(el: ET.Element, name: str):
    return [c for c in el if c.get("name") == name]


def _set_param(el: ET.Element, tag: str, name: str, value: str) -> None:
    for c in _named(el, name):
        el.remove(c)
    ET.SubElement(el, tag, {"name": name, "value": value})


class _Resolver:
    """Put the scene's directory first on Mitsuba's file resolver while loading."""

    def __init__(self, folder: Path):
        self.folder = str(folder)

    def __enter__(self):
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

        self.fr = mi.file_resolver()
        self.saved = [str(self.fr[i]) for i in range(len(self.fr))]
        self.fr.prepend(self.folder)
        return self

    def __exit__(self, *_exc):
        self.fr.clear()
        for p in self.saved:
            self.fr.append(p)
        return False


class FileScene:
    """A Mitsuba XML scene with the Scene interface (name, description, default_roughness,
    resolve_roughness, mitsuba_dict, load, content_hash), ``sensor`` (the sensor alone), ``path``, ``glossy`` (the
    glossy BSDFs found: dicts of shape id, BSDF class, alpha) and ``warnings``."""

    def __init__(self, path: Path, tree: ET.Element, roughness: float | None):
        self.path = path
        self.source = f"file:{path}"
        self.name = path.stem
        self.description = f"Mitsuba scene file {path}"
        self.default_roughness = roughness  # None: as in the file
        self._tree = tree
        self.glossy: list[dict] = []
        self.warnings: list[str] = []

    def __repr__(self) -> str:
        return f"FileScene({str(self.path)!r})"

    def resolve_roughness(self, roughness: float | None) -> float | None:
        return self.default_roughness if roughness is None else float(roughness)

    def emitter_types(self) -> list[str]:
        r"""The plugin type of every ``<emitter>`` of the file (not of its ``<include>``\ d files)."""
        return [e.get("type", "") for e in self._tree.iter("emitter")]

    # -- XML editing ---------------------------------------------------------------------------
    def xml(self, width: int, height: int, roughness: float | None = None) -> str:
        """The edited XML text for this resolution and roughness (None: the file's own)."""
        if not (isinstance(width, int) and isinstance(height, int) and width >= 1 and height >= 1):
            raise HarnessError(f"resolution must be integers >= 1, got {width!r}x{height!r}")
        r = self.resolve_roughness(roughness)
        if r is not None and not (0.0 <= r <= 1.0):
            raise HarnessError(f"roughness must be a GGX alpha in [0, 1], got {r!r}")
        root = copy.deepcopy(self._tree)
        sensors = [s for s in root.iter("sensor")]
        first = sensors[0]
        for s in sensors[1:]:
            for parent in root.iter():
                if s in list(parent):
                    parent.remove(s)
        films = first.findall("film")
        film = films[0] if films else ET.SubElement(first, "film", {"type": "hdrfilm"})
        _set_param(film, "integer", "width", str(width))
        _set_param(film, "integer", "height", str(height))
        for n in _CROP_NAMES:
            for c in _named(film, n):
                film.remove(c)
        for c in film.findall("rfilter"):
            film.remove(c)
        ET.SubElement(film, "rfilter", {"type": "box"})
        if r is not None:
            for b in root.iter("bsdf"):
                t = b.get("type")
                if t in ("roughconductor", "roughplastic", "conductor", "plastic"):
                    if r > 0:
                        b.set("type", _ROUGH_OF.get(t, t))
                        for n in _ALPHA_NAMES:
                            for c in _named(b, n):
                                b.remove(c)
                        ET.SubElement(b, "float", {"name": "alpha", "value": repr(float(r))})
                        ET.SubElement(b, "string", {"name": "distribution", "value": "ggx"})
                    else:
                        b.set("type", _SMOOTH_OF.get(t, t))
                        for n in _ALPHA_NAMES:
                            for c in _named(b, n):
                                b.remove(c)
                elif t == "principled":
                    _set_param(b, "float", "roughness", repr(math.sqrt(float(r))))
        return ET.tostring(root, encoding="unicode")

    # -- the Scene interface ---------------------------------------------------------------------
    def load(self, width: int, height: int, roughness: float | None = None):
        """The loaded ``mi.Scene``; HarnessError if Mitsuba refuses it."""
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

        text = self.xml(width, height, roughness)
        try:
            with _Resolver(self.path.parent):
                return mi.load_string(text)
        except Exception as e:
            raise HarnessError(f"Mitsuba cannot load scene file {self.path}: {_short(e)}") from None

    def sensor(self, width: int, height: int, roughness: float | None = None):
        """The scene's loaded sensor alone (its ``<default>`` parameters with it), without loading
        the shapes: what the cache checks an entry's camera against on every hit."""
        import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

        root = ET.fromstring(self.xml(width, height, roughness))
        alone = ET.Element("scene", root.attrib)
        alone.extend([*root.findall("default"), root.find("sensor")])
        try:
            with _Resolver(self.path.parent):
                return mi.load_string(ET.tostring(alone, encoding="unicode")).sensors()[0]
        except Exception as e:
            raise HarnessError(f"Mitsuba cannot load the sensor of scene file {self.path}: {_short(e)}") from None

    def mitsuba_dict(self, width: int, height: int, roughness: float | None = None) -> dict:
        """A ``mi.load_dict`` dictionary of the file's loaded objects (sensor, shapes, emitters)."""
        sc = self.load(width, height, roughness)
        d = {"type": "scene", "sensor": sc.sensors()[0]}
        if sc.integrator() is not None:
            d["integrator"] = sc.integrator()
        for i, s in enumerate(sc.shapes()):
            d[s.id() or f"shape_{i}"] = s
        for i, e in enumerate(sc.emitters()):
            if not any(e is getattr(s, "emitter", lambda: None)() for s in sc.shapes()):  # area lights ride on shapes
                d[e.id() or f"emitter_{i}"] = e
        return d

    def content_hash(self, width: int, height: int, roughness: float | None = None) -> str:
        """Hash of the edited XML, the bytes of every file it names and the code version."""
        h = hashlib.sha256()
        h.update(FILE_SCENE_VERSION.encode())
        h.update(self.xml(width, height, roughness).encode())
        for ref in sorted(self._referenced_files()):
            p = (self.path.parent / ref) if not os.path.isabs(ref) else Path(ref)
            h.update(ref.encode())
            try:
                h.update(hashlib.sha256(p.read_bytes()).digest())
            except OSError:
                h.update(b"<missing>")
        return h.hexdigest()[:20]

    def _referenced_files(self) -> set[str]:
        return self._referenced_names(self._tree)

    @staticmethod
    def _referenced_names(tree: ET.Element) -> set[str]:
        out = set()
        for el in tree.iter():
            if el.tag == "string" and el.get("name") == "filename" and el.get("value"):
                out.add(el.get("value"))
            if el.tag == "include" and el.get("filename"):
                out.add(el.get("filename"))
        return out


def _short(e: Exception) -> str:
    s = str(e).strip().splitlines()
    return s[-1] if s else type(e).__name__


def _classify(b):
    """(is_glossy, class name, alpha or None) of a loaded BSDF."""
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    flags = int(b.flags())
    lobes = int(mi.BSDFFlags.GlossyReflection) | int(mi.BSDFFlags.DeltaReflection)
    trans = (
        int(mi.BSDFFlags.GlossyTransmission)
        | int(mi.BSDFFlags.DeltaTransmission)
        | int(mi.BSDFFlags.DiffuseTransmission)
    )
    cls = b.class_name()
    params = mi.traverse(b)

    def scalar(suffix):
        for k in params.keys():
            if k == suffix or k.endswith("." + suffix):
                try:
                    return float(np.asarray(params[k]).ravel()[0])
                except Exception:
                    return None
        return None

    if not (flags & lobes) or (flags & trans):
        return False, cls, None
    alpha = scalar("alpha.value")
    if alpha is None:
        alpha = scalar("alpha")
    rough = scalar("roughness.value")
    if rough is not None or cls.startswith("Principled"):
        if rough is not None and rough > PRINCIPLED_MAX_ROUGHNESS:
            return False, cls, rough * rough
        return (
            True,
            "Principled" if cls.startswith("Principled") or rough is not None else cls,
            None if rough is None else rough * rough,
        )
    if flags & int(mi.BSDFFlags.DeltaReflection) and alpha is None:
        alpha = 0.0
    return True, cls, alpha


def _read_tree(p: Path) -> ET.Element:
    """The parsed XML of the scene file ``p`` (a regular file of at most 64 MiB, UTF-8, a <scene>
    with a <sensor>); HarnessError naming the file otherwise."""
    if not p.exists():
        raise HarnessError(f"scene file {p} does not exist")
    if not p.is_file():
        raise HarnessError(f"scene file {p} is not a regular file")
    raw = read_bytes(p, LIMITS["xml"], f"scene file {p}")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise HarnessError(f"scene file {p} is not UTF-8 text ({e.reason} at byte {e.start})") from None
    try:
        tree = ET.fromstring(text)
    except ET.ParseError as e:
        line, col = e.position
        raise HarnessError(f"scene file {p} is not well-formed XML (line {line}, column {col}): {e}") from None
    if tree.tag != "scene":
        raise HarnessError(f"scene file {p}: the root element is <{tree.tag}>, expected <scene>")
    if not tree.findall("sensor"):
        raise HarnessError(f"scene file {p} has no <sensor>; the harness needs a perspective camera")
    return tree


def _check_textured_alpha(p: Path, tree: ET.Element) -> None:
    """HarnessError naming the BSDF plugin, its id and the plugins that can take one when a glossy
    BSDF that takes a constant alpha only (roughplastic; Mitsuba: "wrong type (expected float, got
    object)") is given a texture (or a reference to one) for its alpha."""
    shape_of = {b: s for s in tree.iter("shape") for b in s.iter("bsdf")}
    for b in tree.iter("bsdf"):
        t = b.get("type")
        if t not in GLOSSY_TYPES or t in TEXTURED_ALPHA_TYPES:
            continue
        for c in b:
            if c.tag in ("texture", "ref") and c.get("name") in _ROUGHNESS_NAMES:
                shape = shape_of.get(b)
                who = repr(b.get("id")) if b.get("id") else "without an id"
                on = f" on shape {shape.get('id')!r}" if shape is not None and shape.get("id") else ""
                raise HarnessError(
                    f"scene file {p}: BSDF {who}{on} is a {t!r} with a textured {c.get('name')!r}, which "
                    f"{t} cannot take (Mitsuba: wrong type, expected float); a textured GGX roughness "
                    "works on roughconductor (alpha, alpha_u, alpha_v) and principled (roughness)"
                )


def _check_referenced(p: Path, tree: ET.Element) -> None:
    """HarnessError unless every file the scene names (meshes, textures, includes) that exists is a
    regular file: Mitsuba would block on a FIFO and read a link to /dev/zero without end."""
    for ref in sorted(FileScene._referenced_names(tree)):
        q = (p.parent / ref) if not os.path.isabs(ref) else Path(ref)
        try:
            mode = q.stat().st_mode
        except OSError:
            continue  # missing: Mitsuba names it
        if not stat.S_ISREG(mode):
            raise HarnessError(f"scene file {p}: {ref!r} ({q}) is not a regular file")


def _check_values(p: Path, mi_scene) -> None:
    """The values a scene file sets that the CLI bounds too: the camera (a finite field of view in
    (0, 180) degrees, near < far) and every glossy BSDF's GGX alpha (finite, in [0, 1], like
    ``--roughness``); HarnessError naming the file, the BSDF and the value."""
    from harness.frames.gbuffer import camera_of  # deferred: harness.frames.gbuffer loads drjit

    try:
        camera_of(mi_scene.sensors()[0])
    except ValueError as e:  # FrameError: the camera breaks the Frame contract
        raise HarnessError(f"scene file {p}: the sensor is invalid ({e})") from None
    for s in mi_scene.shapes():
        b = s.bsdf()
        if b is None or not _classify(b)[0]:
            continue
        for name, value in _alpha_values(b):
            on = f" (on shape {s.id()!r})" if s.id() else ""
            raise HarnessError(
                f"scene file {p}: BSDF {b.id() or b.class_name()!r}{on} has {name} = {value!r}; "
                "a GGX alpha must be a finite number in [0, 1] (as --roughness)"
            )


def _alpha_values(b):
    """(parameter, first value outside [0, 1] or not finite) of each alpha or principled roughness
    parameter (every texel of a texture, as Mitsuba evaluates it) of a loaded BSDF that has one."""
    import drjit as dr  # deferred: drjit loads with mitsuba, at the first render
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    params = mi.traverse(b)
    for k in params.keys():
        if not any(n in ("alpha", "alpha_u", "alpha_v", "roughness") for n in k.split(".")):
            continue
        v = params[k]
        if isinstance(v, (int, float)):
            v = np.asarray([v], np.float64)
        elif hasattr(v, "array"):  # a texture's data (a tensor)
            if not dr.is_float_v(v.array):
                # 8- or 16-bit texels (a PNG): Mitsuba evaluates them as texel / (2^bits - 1), raw or
                # through the sRGB curve, always within [0, 1]
                continue
            v = v.array
        if not dr.is_array_v(v):
            try:
                v = np.asarray(v, dtype=np.float64).ravel()
            except (TypeError, ValueError):
                continue
            bad = v[~np.isfinite(v) | (v < 0) | (v > 1)]
            if bad.size:
                yield k, float(bad[0])
            continue
        # on the device, without a float64 copy of the whole texture: its cost is that of one pass
        bad = ~dr.isfinite(v) | (v < 0) | (v > 1)
        if dr.any(bad):
            yield k, float(dr.gather(type(v), v, dr.compress(bad)[0])[0])


def load_scene_file(path, roughness: float | None = None) -> FileScene:
    """Read, parse, load and check a Mitsuba XML scene; HarnessError on any problem.

    ``roughness`` (GGX alpha in [0, 1]) overrides the alpha of every glossy BSDF;
    None keeps the file's own.
    """
    import mitsuba as mi  # deferred: mitsuba is slow to import and picks its variant later

    if mi.variant() is None:
        init_backend("cpu")
    p = Path(path)
    if roughness is not None and not (isinstance(roughness, (int, float)) and 0.0 <= roughness <= 1.0):
        raise HarnessError(f"roughness must be a GGX alpha in [0, 1], got {roughness!r}")
    tree = _read_tree(p)
    scene = FileScene(p.resolve(), tree, None if roughness is None else float(roughness))
    sensor_type = tree.findall("sensor")[0].get("type")
    if sensor_type != "perspective":
        raise HarnessError(f"scene file {p}: the sensor is {sensor_type!r}; only 'perspective' is supported")
    _check_referenced(p, tree)
    _check_textured_alpha(p, tree)

    mi_scene = scene.load(16, 16, None if roughness is None else float(roughness))
    _check_values(p, mi_scene)
    broken = []
    for i, s in enumerate(mi_scene.shapes()):
        b = s.bbox()
        corners = [float(v) for v in (*b.min, *b.max)]
        if not all(math.isfinite(v) for v in corners):
            broken.append(repr(s.id() or f"shape #{i}"))
    if broken:
        raise HarnessError(
            f"scene file {p}: {', '.join(broken)} {'has' if len(broken) == 1 else 'have'} a "
            f"non-finite transform or vertices (NaN or Inf); Mitsuba would drop "
            f"{'it' if len(broken) == 1 else 'them'} silently"
        )
    seen = set()
    for s in mi_scene.shapes():
        b = s.bsdf()
        if b is None:
            continue
        ok, cls, alpha = _classify(b)
        if ok:
            scene.glossy.append({"shape": s.id(), "bsdf": b.id(), "class": cls, "alpha": alpha})
            seen.add(cls)
    if not scene.glossy:
        raise HarnessError(
            f"scene file {p} has no glossy surface: no shape uses roughconductor, roughplastic, "
            f"conductor, plastic or principled (roughness <= {PRINCIPLED_MAX_ROUGHNESS}), "
            "so there is no reflection to score"
        )
    if roughness is not None:
        bad = [
            g
            for g in scene.glossy
            if g["alpha"] is not None and g["class"] != "Principled" and abs(g["alpha"] - float(roughness)) > 1e-6
        ]
        if bad:
            scene.warnings.append(
                "the roughness override did not reach "
                + ", ".join(f"{g['shape']} ({g['class']}, alpha {g['alpha']:g})" for g in bad)
                + " (BSDFs in <include>d files are not edited)"
            )
    if "Principled" in seen:
        scene.warnings.append(
            "principled BSDFs: Mitsuba 3.9.1's principled ignores lobe masks, so the "
            "references on those pixels include its diffuse lobe"
        )
    if tree.findall(".//include"):
        scene.warnings.append("<include>d files are hashed but not edited (film, roughness)")
    return scene
