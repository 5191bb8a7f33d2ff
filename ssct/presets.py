"""The methods as published: for each method, the knobs its publication sets, each with the
value there and the line it comes from. ``ssct.methods`` builds the ``m@paper`` presets
(``ssct.methods.PAPER``) from ``PAPER_VALUES``; docs/methods.md's tables show ``PAPER_SOURCES``
(``harness.report.knob_docs``).

An entry is ``knob: (value, source)``; a value of ``DEFAULT`` keeps the settings class's default
and only says why (a knob the publication has no use for). A knob without an entry keeps the
class's default. The sources are the paper (Hermanns and Franke, SIGGRAPH 2014 poster), GPU Pro 5
(ch. II.4), Hermanns' shaders (``LukasBanana/ForkENGINE``, commit 8b575bd, ``shaders/``) and
FidelityFX SSSR v1.3 (commit 34dcacd); docs/methods.md says more.
"""

from __future__ import annotations

import math

__all__ = ["DEFAULT", "PAPER_VALUES", "PAPER_SOURCES"]


class _Default:
    def __repr__(self) -> str:
        return "DEFAULT"


#: The value of an entry that keeps the settings class's default.
DEFAULT = _Default()

_TRACE = "SSLRRayTracePixelShader.glsl"
_RESOLVE = "SSLRReflectionPixelShader.glsl"
_CONE = "SSCTReflectionPixelShader.glsl"
_NO_END_HIT = "the publication has no end-of-ray hit"

# SSLR: Hermanns' SSLR (ForkENGINE SSLRRayTracePixelShader.glsl, SSLRReflectionPixelShader.glsl),
# the SSLR the paper measured.
_SSLR = {
    "thickness": (math.inf, f"`{_TRACE}:90`: `depthDelta < 0` is a hit"),
    "border_fade": (0.0, "neither SSLR shader fades"),
    "border_fade_shape": (DEFAULT, "no fade"),
    "fallback": ("none", "neither SSLR shader reads an environment: what is missing stays missing"),
    "self_hit": ("none", "no test"),
    "backface": (False, "no test"),
    "end_hit": (False, _NO_END_HIT),
    "max_steps": (200, f"`{_TRACE}:16` (`MAX_ITERATIONS 200`)"),
    "stride_px": (DEFAULT, "not used by `uv_roughness`"),
    "stride_mode": ("uv_roughness", f"`{_TRACE}:18-19, 126`: a stride of `mix(0.001, 0.1, roughness)` uv"),
    "extent_steps": (DEFAULT, "not used by `uv_roughness`"),
    "glossy_first_stride": (
        DEFAULT,
        f"not used by `uv_roughness`, whose stride grows with roughness (`{_TRACE}:18-19`)",
    ),
    "glossy_stride": (
        DEFAULT,
        f"not used by `uv_roughness`, whose stride grows with roughness: `mix(0.001, 0.1, roughness)` (`{_TRACE}:18-19`)",
    ),
    "refine_steps": (0, f"`{_TRACE}:96`: the midpoint of the last two samples"),
    "footprint": (
        "hermanns",
        f"`{_RESOLVE}:14, 46-50`: `lod = 2 mipCount roughness rayLength`, `rayLength = 5 min(d_uv, 1)`; "
        f"`{_TRACE}` (a = min(distance, 1))",
    ),
    "mask": (
        False,
        f"the mask is bound but not read (`{_RESOLVE}:23, 53`): the trace colour is blurred with misses as black",
    ),
}

# HZCT: GPU Pro 5 ch. II.4 where the book prints it; the cone angle, which the book derives from a
# specular-power mapping it does not print, and the fade widths from Hermanns' HZCT (ForkENGINE).
_HZCT = {
    "thickness": (math.inf, "no thickness test"),
    "border_fade": (
        0.2,
        f"the book fades at the borders (p.198, Listing 4.8 not retrieved); ForkENGINE `{_CONE}:50-51, 829`: "
        "a fade over 2 |uv - 0.5| from 0.8 to 1.0",
    ),
    "border_fade_shape": ("radial", f"ForkENGINE `{_CONE}:50-51, 829`: 2 |uv - 0.5|"),
    "self_hit": ("none", "no test"),
    "backface": (False, "no test"),
    "end_hit": (False, _NO_END_HIT),
    "max_iterations": (64, f"GPU Pro 5 demo; ForkENGINE `HIZ_MAX_ITERATIONS` (`{_CONE}:40`)"),
    "thick_traversal": (False, "GPU Pro 5 (min-Z traversal): the depth buffer is infinitely thick"),
    "hiz_climb": (
        "always",
        "GPU Pro 5 (the traversal's level + 1 after a crossing): one level up after every cell crossing",
    ),
    "cone_steps": (7, f"GPU Pro 5 Listing 4.7; ForkENGINE `{_CONE}:628`"),
    "visibility": (True, "GPU Pro 5 pre-integration pass"),
    "visibility_model": (
        "book",
        "GPU Pro 5 Listing 4.4, as printed, stored in UNORM: `saturate(mean_i(z_i / (z_max - z_min) V_i))`",
    ),
    "visibility_depth": (False, 'the book\'s cone-sphere/min-max weight is "in the demo code", not printed'),
    "cone_angle": (
        "hermanns",
        "the book's roughness-to-power mapping is not printed (p.187); ForkENGINE `RoughnessToConeAngle` "
        f"(`{_CONE}:512-515`) halved (`:614`): half angle = roughness / 2 radians",
    ),
    "first_circle": ("apex", "GPU Pro 5 eq. 4.2 and Listing 4.7: the triangle ends at the hit"),
    "footprint": ("log2", f"GPU Pro 5 Listing 4.7; ForkENGINE `{_CONE}:643`: mip = log2(r_uv max(W, H))"),
    "sigma_per_radius": (DEFAULT, "not used by `log2`"),
    "aniso_taps": (1, "GPU Pro 5: round circles"),
    "stop_at_reflector": (False, "GPU Pro 5: 7 circles or a full weight"),
    "normalize": (
        False,
        "GPU Pro 5 p.190: what is missing stays missing (the book blends in a cube map, which the harness has not)",
    ),
    "facing_fade": (10.0, f"GPU Pro 5 p.198; ForkENGINE `FADE_MIRROR_FACTOR` (`{_CONE}:52, 834`): `saturate(10 r_z)`"),
    "fallback": (
        "auto",
        "GPU Pro 5 p.190: where the weight does not reach 1, blend in the rest from cube maps of the same roughness",
    ),
}

# SSCT: Hermanns' shader (ForkENGINE SSCTReflectionPixelShader.glsl, SSCTVisibilityMapPixelShader.glsl):
# HZCT's values with Hermanns' changes, and the fallback.
_SSCT = {
    **_HZCT,
    "visibility_model": ("hermanns", "`SSCTVisibilityMapPixelShader.glsl:56-60`: `mean_i(z_i / max_j z_j V_i)`"),
    "first_circle": ("extend", f"`{_CONE}:626`: h += 2 tan(theta) h"),
    "normalize": (True, f"`{_CONE}:662`: the colour divided by the accumulated weight"),
    "fallback": ("none", f"the shader's env-map fallback is off by default (`{_CONE}:667-682, 845-860`)"),
    "facing_fade": (10.0, f"dropped with the fallback (`{_CONE}:831-841`): no effect"),
    "fallback_epsilon": (
        1e-5,
        f"`HIZ_VIEWDIR_EPSILON`, `{_CONE}:41, 237` (there on the post-projective step; here on the relative "
        "1/z step per pixel)",
    ),
    "fallback_steps": (100, f"`LRM_MAX_ITERATIONS`, `{_CONE}:43`"),
    "fallback_first_step": (0.001, f"`{_CONE}:455`: 0.001 uv"),
    "fallback_step_unit": ("uv", f"`{_CONE}:455`"),
    "fallback_growth": (1.5, f"`{_CONE}:498`"),
    "fallback_refine_steps": (30, f"`BS_MAX_ITERATIONS`, `{_CONE}:44`"),
    "fallback_retry": ("none", f"`{_CONE}:237`: only rays at or below `fallback_epsilon` are marched"),
    "fallback_mode": ("linear", f"`{_CONE}:455-520`: the linear march"),
    "fallback_iterations": (DEFAULT, "not used by `linear`"),
}

# SSSR: FidelityFX SSSR v1.3's sample defaults where they apply (sample/src/DX12/Sources/UI.cpp:406-413,
# ffx-sssr/ffx_sssr.h FFX_SSSR_ValidateHit). One ray per pixel where FidelityFX shoots one per 2x2
# quad and copies it; its spatial denoiser (ffx-dnsr) is not Stachowiak's resolve: no resolve.
_DNSR = (
    "v1.3 denoises with FidelityFX-Denoiser (submodule `ffx-dnsr`, commit d7dfecb), whose sources are not in "
    "the stored tree: its radius and sample count are **not verified**, so the preset has no resolve"
)
_SSSR = {
    "thickness": (
        0.015,
        "`depthBufferThickness = 0.015f` (`UI.cpp:409`). FidelityFX reads it as an absolute view-space distance "
        "with a soft confidence `(1 - smoothstep(0, t, d))^2` (`ffx-sssr/ffx_sssr.h:167-168`); here it is the "
        "harness's relative band (fraction of the depth), an approximation",
    ),
    "border_fade": (
        0.05,
        "`ffx_sssr.h:161-163`: smoothstep over 0.05 of the height at each border (here linear, `rect`)",
    ),
    "self_hit": (
        "distance",
        "`ffx_sssr.h:134-137`: hits within 2 px (both axes) of the origin are rejected (here 1 px)",
    ),
    "backface": (True, "`ffx_sssr.h:151-154`"),
    "fallback": ("auto", "the sample blends the environment map by the hit's confidence, `lerp(env, hit, confidence)`"),
    "rays_per_pixel": (
        1,
        "`samplesPerQuad = 1` (`sample/src/DX12/Sources/UI.cpp:413`; VK `UI.cpp:414`): one ray per 2x2 quad, "
        "copied to the other three (`Intersect.hlsl:198-210`), plus variance-guided extra rays (`:403`). "
        "Not reproduced: 1 ray per pixel here",
    ),
    "resolve_radius": (0.0, _DNSR),
    "resolve_samples": (0, _DNSR),
    "roughness_threshold": (
        0.2,
        "`roughnessThreshold = 0.2f` (`UI.cpp:410`): rougher pixels take the environment map alone (the "
        "fallback; black where the scene has none)",
    ),
    "max_iterations": (128, "`maxTraversalIterations = 128` (`UI.cpp:406`; VK `:407`)"),
    "hiz_climb": (
        "always",
        "`FFX_SSSR_HierarchicalRaymarch` (`ffx-sssr/ffx_sssr.h`): `current_mip += skipped_tile ? 1 : -1`",
    ),
    "fallback_mode": (
        "linear",
        "FidelityFX's hierarchical march handles both directions; the Hi-Z tracer here does not, so the preset "
        "keeps SSCT's fallback march for rays towards the camera",
    ),
}

#: method -> knob -> (published value or DEFAULT, source)
_PUBLISHED = {"sslr": _SSLR, "hzct": _HZCT, "ssct": _SSCT, "sssr": _SSSR}

#: method -> {knob: published value}: the knobs a preset sets (``ssct.methods.PAPER`` is built from it).
PAPER_VALUES = {m: {k: v for k, (v, _) in knobs.items() if v is not DEFAULT} for m, knobs in _PUBLISHED.items()}
#: method -> {knob: source}: where the publication sets the knob (or why it has none).
PAPER_SOURCES = {m: {k: src for k, (_, src) in knobs.items()} for m, knobs in _PUBLISHED.items()}
