/* The case viewer of the ssct-harness reports: HDR images and error maps drawn on canvases,
 * one exposure control, zoom (wheel) and pan (drag) in sync across every canvas of a viewer,
 * nearest-neighbour pixels, a per-pixel readout of the stored values (beside the main view, and
 * under every canvas of the grid), a flip-book (keys 1-9, arrows, space), an A|B slider (drag its
 * divider), |A - B| and a signed A - B (diverging colours, white at 0), display modes (x 2^EV and
 * clip, HDR-FLIP's ACES curve, false colour of the luminance; sRGB or a gamma; an offset) and a
 * histogram with percentiles under every error map.
 *
 * Data: <script type="application/json" class="viewer-data"> inside each .viewer element:
 *   {w, h, ev, main_base, grid_base, scales: {kind: {vmin, vmax, log10, lut}}, luts: {false, signed},
 *    aces: [6 coefficients], flip_exposures, a, b, flip: [ids],
 *    layers: [{id, title, kind: "hdr" | "map", map: kind, ev_offset, data: base64, fdata: base64}]}
 * HDR payloads are zlib-deflated half floats, RGB interleaved, low bytes then high bytes; map
 * payloads are deflated bytes: 0..254 along the scale, 255 = not reflective (hatched), and their
 * float32 values (fdata: the 4 byte planes of every value, lowest first, deflated). The default
 * display transform is harness.scoring.display.display: x 2^EV, clip to [0, 1], exact sRGB OETF;
 * "aces" is harness.scoring.display.aces_flip (the coefficients come with the data).
 * No library: a few hundred lines do what the report needs, offline and under a strict CSP.
 */
(function () {
  "use strict";
  var H2F = new Float32Array(65536);
  (function () {
    for (var h = 0; h < 65536; h++) {
      var s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 31, f = h & 1023;
      H2F[h] = e === 0 ? s * f * Math.pow(2, -24) : e === 31 ? (f ? NaN : s * Infinity)
        : s * (1 + f / 1024) * Math.pow(2, e - 15);
    }
  })();
  var ZOOMS = [0.25, 0.5, 1, 2, 3, 4, 6, 8, 12, 16, 24, 32];
  var MAX_EV = 12, MIN_EV = -8;

  function bytesOf(b64) {
    var bin = atob(b64), n = bin.length, out = new Uint8Array(n);
    for (var i = 0; i < n; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  function inflate(b64) {
    var stream = new Blob([bytesOf(b64)]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Response(stream).arrayBuffer().then(function (b) { return new Uint8Array(b); });
  }
  function oetf(x) { return x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055; }
  function to8(x) { x = x > 0 ? (x < 1 ? x : 1) : 0; return Math.floor(oetf(x) * 255 + 0.5); }
  function hatch(x, y) { return (((x + y) / 3) | 0) % 2 === 0 ? 92 : 56; }
  function fmtv(v) { return !isFinite(v) ? String(v) : v === 0 ? "0" : v.toPrecision(5); }
  function fmtf(v) {                  // a map's float, 6 significant digits
    return !isFinite(v) ? String(v) : v !== 0 && Math.abs(v) < 1e-3 ? v.toExponential(5) : String(Number(v.toPrecision(6)));
  }
  function lum(r, g, b) { return 0.2126 * r + 0.7152 * g + 0.0722 * b; }
  /* the q-th percentile (0..100) of sorted values, interpolated linearly as numpy.percentile does */
  function percentile(sorted, q) {
    var n = sorted.length;
    if (!n) return NaN;
    var pos = q / 100 * (n - 1), lo = Math.floor(pos), hi = Math.min(n - 1, lo + 1);
    return sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo);
  }
  var TEXT_TAGS = {INPUT: 1, SELECT: 1, TEXTAREA: 1};
  var PRESS_TAGS = {BUTTON: 1, A: 1, SUMMARY: 1, INPUT: 1, SELECT: 1, TEXTAREA: 1};
  function evText(ev) { return (ev >= 0 ? "+" : "") + ev.toFixed(1) + " EV (×" + Math.pow(2, ev).toPrecision(3).replace(/\.?0+$/, "") + ")"; }

  function Viewer(root) {
    var self = this;
    var cfg = JSON.parse(root.querySelector("script.viewer-data").textContent);
    this.root = root; this.cfg = cfg; this.w = cfg.w; this.h = cfg.h;
    this.layers = {}; this.order = [];
    cfg.layers.forEach(function (l) {
      var off = document.createElement("canvas");
      off.width = cfg.w; off.height = cfg.h;
      var ctx = off.getContext("2d");
      self.layers[l.id] = {id: l.id, title: l.title, kind: l.kind, map: l.map, evo: l.ev_offset || 0,
                           payload: l.data, fpayload: l.fdata || null, off: off, ctx: ctx,
                           img: ctx.createImageData(cfg.w, cfg.h), ev: null};
      self.order.push(l.id);
    });
    this.flip = cfg.flip || this.order;
    this.state = {ev: cfg.ev, z: 1, cx: cfg.w / 2, cy: cfg.h / 2, mode: "flip", a: cfg.a, b: cfg.b, split: 0.5,
                  hover: null, tone: "clip", curve: "srgb", gamma: 2.2, offset: 0};
    this.diff = document.createElement("canvas");
    this.diff.width = cfg.w; this.diff.height = cfg.h;
    this.views = [];
    root.querySelectorAll("canvas[data-layer], canvas.main").forEach(function (c) {
      var main = c.classList.contains("main");
      var base = main ? cfg.main_base : cfg.grid_base;
      var v = {canvas: c, main: main, base: base, layer: c.dataset.layer, ctx: c.getContext("2d")};
      self.size(v);
      self.views.push(v);
      self.bind(v);
    });
    this.controls();
    this.snap();
    window.addEventListener("resize", function () { self.snap(); });
  }

  /* the main view and the grid on whole CSS pixels (the text above them may end on a fraction):
     canvases drawn without resampling, and each mouse position inside one image pixel */
  Viewer.prototype.snap = function () {
    [".top-row", "table.vgrid"].forEach(function (sel) {
      var el = this.root.querySelector(sel);
      if (!el) return;
      el.style.marginTop = "";
      var top = el.getBoundingClientRect().top + window.scrollY, base = parseFloat(getComputedStyle(el).marginTop) || 0;
      var frac = Math.ceil(top - 1e-6) - top;
      if (frac > 1e-6) el.style.marginTop = (base + frac) + "px";
    }, this);
  };

  Viewer.prototype.size = function (v) {
    var dpr = window.devicePixelRatio || 1, cw = Math.round(this.w * v.base), ch = Math.round(this.h * v.base);
    v.cw = cw; v.ch = ch; v.dpr = dpr;
    v.canvas.style.width = cw + "px"; v.canvas.style.height = ch + "px";
    v.canvas.width = Math.round(cw * dpr); v.canvas.height = Math.round(ch * dpr);
  };

  Viewer.prototype.load = function () {
    var self = this, n = this.w * this.h;
    return Promise.all(this.order.map(function (id) {
      var l = self.layers[id];
      var floats = !l.fpayload ? Promise.resolve(null) : inflate(l.fpayload).then(function (raw) {
        var bytes = new Uint8Array(4 * n);            // byte planes back to little-endian float32
        for (var k = 0; k < 4; k++) for (var i = 0; i < n; i++) bytes[4 * i + k] = raw[k * n + i];
        l.f = new Float32Array(bytes.buffer);
      });
      return Promise.all([inflate(l.payload), floats]).then(function (got) {
        var raw = got[0];
        if (l.kind === "hdr") {
          var vals = new Float32Array(3 * n), lo = raw.subarray(0, 3 * n), hi = raw.subarray(3 * n);
          for (var i = 0; i < 3 * n; i++) vals[i] = H2F[lo[i] | (hi[i] << 8)];
          l.vals = vals;
        } else {
          l.q = raw;
        }
        l.payload = l.fpayload = null;
      });
    })).then(function () { self.histograms(); self.drawAll(); });
  };

  /* linear value (exposed) -> display value in [0, 1]: offset, tone curve (clip or HDR-FLIP's ACES),
     then the sRGB OETF or x^(1/gamma) */
  Viewer.prototype.encoder = function () {
    var st = this.state, a = this.cfg.aces, aces = st.tone === "aces", srgb = st.curve !== "gamma";
    var ig = 1 / (st.gamma > 0 ? st.gamma : 2.2), off = st.offset || 0;
    return function (x) {
      x += off;
      if (aces) { x = x > 0 ? x : 0; x = (x * (a[0] * x + a[1]) + a[2]) / (x * (a[3] * x + a[4]) + a[5]); }
      x = x > 0 ? (x < 1 ? x : 1) : 0;
      return srgb ? oetf(x) : Math.pow(x, ig);
    };
  };

  /* what the current display settings make of a linear value of a layer at 0 EV offset (tests) */
  Viewer.prototype.displayValue = function (x) { return this.encoder()(x * Math.pow(2, this.state.ev)); };

  /* the layer's pixels at the current exposure, in its offscreen canvas */
  Viewer.prototype.paint = function (l) {
    var st = this.state, ev = st.ev, px = l.img.data, w = this.w, n = this.w * this.h, i;
    if (l.kind === "hdr") {
      var key = [ev, st.tone, st.curve, st.gamma, st.offset].join();
      if (l.ev === key) return;
      var k = Math.pow(2, ev + l.evo), v = l.vals;
      if (st.tone === "clip" && st.curve !== "gamma" && !st.offset) {   // the scores' display transform
        for (i = 0; i < n; i++) {
          px[4 * i] = to8(v[3 * i] * k); px[4 * i + 1] = to8(v[3 * i + 1] * k); px[4 * i + 2] = to8(v[3 * i + 2] * k);
          px[4 * i + 3] = 255;
        }
      } else if (st.tone === "false") {      // the luminance through a perceptual colour map
        var enc = this.encoder(), fl = this.cfg.luts["false"];
        for (i = 0; i < n; i++) {
          var c0 = fl[Math.round(enc(lum(v[3 * i], v[3 * i + 1], v[3 * i + 2]) * k) * 254)];
          px[4 * i] = c0[0]; px[4 * i + 1] = c0[1]; px[4 * i + 2] = c0[2]; px[4 * i + 3] = 255;
        }
      } else {
        var e = this.encoder();
        for (i = 0; i < 3 * n; i++) px[i + (i / 3 | 0)] = Math.floor(e(v[i] * k) * 255 + 0.5);
        for (i = 0; i < n; i++) px[4 * i + 3] = 255;
      }
      l.ev = key;
    } else {
      if (l.ev !== null) return;
      var lut = this.cfg.scales[l.map].lut, q = l.q;
      for (i = 0; i < n; i++) {
        if (q[i] === 255) { var g = hatch(i % w, (i / w) | 0); px[4 * i] = px[4 * i + 1] = px[4 * i + 2] = g; }
        else { var c = lut[q[i]]; px[4 * i] = c[0]; px[4 * i + 1] = c[1]; px[4 * i + 2] = c[2]; }
        px[4 * i + 3] = 255;
      }
      l.ev = 0;
    }
    l.ctx.putImageData(l.img, 0, 0);
  };

  /* |A - B|: of the linear values through the display transform when both are HDR, else of the colours */
  Viewer.prototype.paintDiff = function () {
    var A = this.layers[this.state.a], B = this.layers[this.state.b], n = this.w * this.h, i, c;
    this.paint(A); this.paint(B);
    var ctx = this.diff.getContext("2d"), img = ctx.createImageData(this.w, this.h), px = img.data;
    if (A.kind === "hdr" && B.kind === "hdr") {
      var k = Math.pow(2, this.state.ev + A.evo);
      for (i = 0; i < n; i++) {
        for (c = 0; c < 3; c++) px[4 * i + c] = to8(Math.abs(A.vals[3 * i + c] - B.vals[3 * i + c]) * k);
        px[4 * i + 3] = 255;
      }
    } else {
      var a = A.img.data, b = B.img.data;
      for (i = 0; i < 4 * n; i++) px[i] = (i & 3) === 3 ? 255 : Math.abs(a[i] - b[i]);
    }
    ctx.putImageData(img, 0, 0);
  };

  /* A - B, signed: diverging colours (white at 0, blue where A < B, red where A > B), full at +-1:
     of the luminance x 2^EV for two images, on the scale of the maps (floats) for two maps of one
     kind, else of the drawn colours' luminance */
  Viewer.prototype.paintSigned = function () {
    var A = this.layers[this.state.a], B = this.layers[this.state.b], n = this.w * this.h, w = this.w, i, d;
    this.paint(A); this.paint(B);
    var ctx = this.diff.getContext("2d"), img = ctx.createImageData(this.w, this.h), px = img.data;
    var lut = this.cfg.luts.signed, maps = A.kind === "map" && B.kind === "map";
    var sc = maps ? this.cfg.scales[A.map] : null, same = maps && A.map === B.map && A.f && B.f;
    var k = Math.pow(2, this.state.ev + A.evo), a = A.img.data, b = B.img.data;
    for (i = 0; i < n; i++) {
      if (maps && (A.q[i] === 255 || B.q[i] === 255)) {
        var g = hatch(i % w, (i / w) | 0); px[4 * i] = px[4 * i + 1] = px[4 * i + 2] = g; px[4 * i + 3] = 255; continue;
      }
      if (A.kind === "hdr" && B.kind === "hdr") {
        d = (lum(A.vals[3 * i], A.vals[3 * i + 1], A.vals[3 * i + 2]) - lum(B.vals[3 * i], B.vals[3 * i + 1], B.vals[3 * i + 2])) * k;
      } else if (same && sc.log10) {
        d = (Math.log10(Math.max(A.f[i], 1e-30)) - Math.log10(Math.max(B.f[i], 1e-30))) / (sc.vmax - sc.vmin);
      } else if (same) {
        d = (A.f[i] - B.f[i]) / (sc.vmax - sc.vmin);
      } else if (maps) {
        d = (A.q[i] - B.q[i]) / 254;
      } else {
        d = (lum(a[4 * i], a[4 * i + 1], a[4 * i + 2]) - lum(b[4 * i], b[4 * i + 1], b[4 * i + 2])) / 255;
      }
      d = d > -1 ? (d < 1 ? d : 1) : -1;
      var c = lut[Math.round((d + 1) * 127)];
      px[4 * i] = c[0]; px[4 * i + 1] = c[1]; px[4 * i + 2] = c[2]; px[4 * i + 3] = 255;
    }
    ctx.putImageData(img, 0, 0);
  };

  /* under every error map: the histogram of its float values over the reflective pixels (on the
     map's scale, log10 for relMSE), and its p50, p90, p99 and max */
  Viewer.prototype.histograms = function () {
    var self = this, BINS = 48;
    this.root.querySelectorAll("[data-hist]").forEach(function (el) {
      var l = self.layers[el.dataset.hist];
      if (!l || !l.f) return;
      var sc = self.cfg.scales[l.map], vals = [], i;
      for (i = 0; i < l.q.length; i++) if (l.q[i] !== 255) vals.push(l.f[i]);
      var sorted = Float64Array.from(vals).sort();
      var p = {p50: percentile(sorted, 50), p90: percentile(sorted, 90), p99: percentile(sorted, 99),
               max: sorted.length ? sorted[sorted.length - 1] : NaN, n: sorted.length};
      var counts = new Array(BINS).fill(0);
      for (i = 0; i < sorted.length; i++) {
        var t = sc.log10 ? Math.log10(Math.max(sorted[i], 1e-30)) : sorted[i];
        var b = Math.floor((t - sc.vmin) / (sc.vmax - sc.vmin) * BINS);
        counts[b < 0 ? 0 : b >= BINS ? BINS - 1 : b]++;
      }
      el.dataset.pct = JSON.stringify(p);
      el.dataset.counts = JSON.stringify(counts);
      el.querySelector(".pct").textContent = p.n ? "p50 " + p.p50.toPrecision(3) + " · p90 " + p.p90.toPrecision(3) +
        " · p99 " + p.p99.toPrecision(3) + " · max " + p.max.toPrecision(3) : "no reflective pixel";
      var NS = "http://www.w3.org/2000/svg", W = Number(el.dataset.w) || 320, H = 44;
      var svg = document.createElementNS(NS, "svg"), top = Math.max.apply(null, counts) || 1, bw = W / BINS;
      svg.setAttribute("width", W); svg.setAttribute("height", H); svg.setAttribute("class", "histc");
      function rect(x, y, w, h, fill) {
        var r = document.createElementNS(NS, "rect");
        r.setAttribute("x", x); r.setAttribute("y", y); r.setAttribute("width", w); r.setAttribute("height", h);
        r.setAttribute("fill", fill); svg.appendChild(r); return r;
      }
      rect(0, 0, W, H, "#f4f4f4");
      counts.forEach(function (c, j) {           // bar heights on a square-root scale, coloured by the map
        var col = sc.lut[Math.min(254, Math.round((j + 0.5) / BINS * 254))], h = Math.sqrt(c / top) * (H - 2);
        if (c) rect(j * bw, H - h, Math.max(1, bw - 1), h, "rgb(" + col.join(",") + ")");
      });
      [["p50", "#000"], ["p90", "#555"], ["p99", "#c00"]].forEach(function (m) {
        var t = sc.log10 ? Math.log10(Math.max(p[m[0]], 1e-30)) : p[m[0]];
        var x = Math.max(0, Math.min(W - 1, (t - sc.vmin) / (sc.vmax - sc.vmin) * W));
        var r = rect(Math.round(x), 0, 1, H, m[1]), tt = document.createElementNS(NS, "title");
        tt.textContent = m[0] + " " + p[m[0]]; r.appendChild(tt);
      });
      el.insertBefore(svg, el.firstChild);
    });
  };

  Viewer.prototype.transform = function (v) {
    var s = v.base * this.state.z;
    return {s: s, ox: v.cw / 2 - this.state.cx * s, oy: v.ch / 2 - this.state.cy * s};
  };

  Viewer.prototype.draw = function (v) {
    var st = this.state, ctx = v.ctx, t = this.transform(v), W = this.w * t.s, H = this.h * t.s;
    ctx.setTransform(v.dpr, 0, 0, v.dpr, 0, 0);
    ctx.fillStyle = "#202020"; ctx.fillRect(0, 0, v.cw, v.ch);
    ctx.imageSmoothingEnabled = false;
    if (!v.main) {
      var l = this.layers[v.layer]; this.paint(l);
      ctx.drawImage(l.off, t.ox, t.oy, W, H);
    } else if (st.mode === "diff") {
      this.paintDiff(); ctx.drawImage(this.diff, t.ox, t.oy, W, H);
    } else if (st.mode === "signed") {
      this.paintSigned(); ctx.drawImage(this.diff, t.ox, t.oy, W, H);
    } else {
      var A = this.layers[st.a]; this.paint(A);
      ctx.drawImage(A.off, t.ox, t.oy, W, H);
      if (st.mode === "slider") {
        var B = this.layers[st.b], x = st.split * v.cw; this.paint(B);
        ctx.save(); ctx.beginPath(); ctx.rect(x, 0, v.cw - x, v.ch); ctx.clip();
        ctx.drawImage(B.off, t.ox, t.oy, W, H); ctx.restore();
        ctx.fillStyle = "#fff"; ctx.fillRect(x - 1, 0, 2, v.ch);
      }
    }
    if (st.hover && t.s >= 3) {
      ctx.strokeStyle = "#0ff"; ctx.lineWidth = 1;
      ctx.strokeRect(t.ox + st.hover[0] * t.s + 0.5, t.oy + st.hover[1] * t.s + 0.5, t.s - 1, t.s - 1);
    }
    v.canvas.dataset.zoom = String(st.z);
    v.canvas.dataset.center = st.cx.toFixed(3) + "," + st.cy.toFixed(3);
  };

  Viewer.prototype.drawAll = function () {
    var self = this, st = this.state;
    this.views.forEach(function (v) { self.draw(v); });
    var r = this.root;
    r.querySelector(".ev-value").textContent = evText(st.ev);
    r.querySelector("input.exposure").value = String(st.ev);
    r.querySelector(".zoom-value").textContent = (st.z >= 1 ? st.z + ":1" : "1:" + (1 / st.z)) + " (" +
      (st.z * this.cfg.grid_base) + "× in the grid, " + (st.z * this.cfg.main_base) + "× here)";
    r.querySelectorAll("button[data-mode]").forEach(function (b) { b.classList.toggle("on", b.dataset.mode === st.mode); });
    r.querySelector("select.sel-a").value = st.a;
    r.querySelector("select.sel-b").value = st.b;
    var title = this.layers[st.a].title, bt = this.layers[st.b].title;
    r.querySelector(".shown").textContent = st.mode === "flip" ? title : st.mode === "slider" ?
      title + " | " + bt : st.mode === "signed" ? title + " − " + bt + " (signed)" : "|" + title + " − " + bt + "|";
    r.dataset.mode = st.mode;
    r.querySelector("select.tone").value = st.tone;
    r.querySelector("select.curve").value = st.curve;
    r.querySelectorAll(".fb button[data-layer]").forEach(function (b) { b.classList.toggle("on", b.dataset.layer === st.a); });
    r.dataset.state = JSON.stringify({ev: st.ev, z: st.z, cx: st.cx, cy: st.cy, mode: st.mode, a: st.a, b: st.b, split: st.split,
                                      tone: st.tone, curve: st.curve, gamma: st.gamma, offset: st.offset});
  };

  Viewer.prototype.value = function (l, x, y) {
    var i = y * this.w + x;
    if (l.kind === "hdr") return [l.vals[3 * i], l.vals[3 * i + 1], l.vals[3 * i + 2]];
    return l.q[i];
  };

  /* a map's value at a pixel as text: its float value, or from its level when it came without floats */
  Viewer.prototype.mapText = function (l, x, y) {
    var i = y * this.w + x, q = l.q[i], sc = this.cfg.scales[l.map];
    if (q === 255) return "–";                        // not reflective: not scored (the caption says so)
    if (l.f) return fmtf(l.f[i]);
    var t = sc.vmin + q / 254 * (sc.vmax - sc.vmin), val = sc.log10 ? Math.pow(10, t) : t;
    return (q === 254 ? "≥ " : q === 0 ? "≤ " : "") + (sc.log10 ? val.toPrecision(2) : val.toFixed(3));
  };

  Viewer.prototype.readout = function () {
    var self = this, h = this.state.hover, r = this.root;
    var scored = h && this.order.some(function (id) { var l = self.layers[id]; return l.q && l.q[h[1] * self.w + h[0]] !== 255; });
    r.querySelector(".pixel").textContent = h ? "pixel x " + h[0] + ", y " + h[1] + (scored ? "" : " · not reflective: no map scores it")
      : "hover an image";
    r.querySelectorAll("[data-value]").forEach(function (td) {
      var l = self.layers[td.dataset.value];
      if (!h || !l || !l.vals && !l.q) { td.textContent = ""; return; }
      if (l.kind === "hdr") { td.textContent = self.value(l, h[0], h[1]).map(fmtv).join(" "); return; }
      td.textContent = self.mapText(l, h[0], h[1]);
    });
  };

  Viewer.prototype.at = function (v, e) {
    var rect = v.canvas.getBoundingClientRect();
    return [(e.clientX - rect.left) * v.cw / rect.width, (e.clientY - rect.top) * v.ch / rect.height];
  };

  Viewer.prototype.zoomTo = function (z, v, m) {
    var st = this.state;
    if (v && m) {            // keep the image point under the mouse where it is
      var s0 = v.base * st.z, s1 = v.base * z;
      var px = st.cx + (m[0] - v.cw / 2) / s0, py = st.cy + (m[1] - v.ch / 2) / s0;
      st.cx = px - (m[0] - v.cw / 2) / s1; st.cy = py - (m[1] - v.ch / 2) / s1;
    }
    st.z = z;
    if (z <= 1 && !m) { st.cx = this.w / 2; st.cy = this.h / 2; }
    this.drawAll();
  };

  Viewer.prototype.step = function (dir, v, m) {
    var z = this.state.z, i = ZOOMS.indexOf(z);
    if (i < 0) { i = 0; while (i < ZOOMS.length - 1 && ZOOMS[i] < z) i++; }
    i = Math.max(0, Math.min(ZOOMS.length - 1, i + dir));
    this.zoomTo(ZOOMS[i], v, m);
  };

  Viewer.prototype.bind = function (v) {
    var self = this, st = this.state, drag = null;
    v.canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      self.step(e.deltaY < 0 ? 1 : -1, v, self.at(v, e));
    }, {passive: false});
    v.canvas.addEventListener("pointerdown", function (e) {
      var m = self.at(v, e);
      var split = v.main && st.mode === "slider" && Math.abs(m[0] - st.split * v.cw) < 14;
      drag = {m: m, split: split, cx: st.cx, cy: st.cy};
      if (split) { st.split = Math.max(0, Math.min(1, m[0] / v.cw)); self.drawAll(); }
      if (v.canvas.setPointerCapture) v.canvas.setPointerCapture(e.pointerId);
      e.preventDefault();
    });
    /* moves are taken from the canvas's parent: the browser hit-tests a rounded point, so a pointer
       on the canvas's last half pixel would otherwise reach the element beside it, not the canvas */
    var area = v.canvas.parentElement || v.canvas;
    area.addEventListener("pointermove", function (e) {
      var m = self.at(v, e), t = self.transform(v);
      var inside = m[0] >= 0 && m[1] >= 0 && m[0] < v.cw && m[1] < v.ch;
      if (!inside && !drag) {
        if (st.hover && v.hovering) { v.hovering = false; st.hover = null; self.readout(); self.drawAll(); }
        return;
      }
      active = self; v.hovering = true;
      if (drag && drag.split) {
        st.split = Math.max(0, Math.min(1, m[0] / v.cw));
      } else if (drag) {
        st.cx = drag.cx - (m[0] - drag.m[0]) / t.s; st.cy = drag.cy - (m[1] - drag.m[1]) / t.s;
      }
      var x = Math.floor((m[0] - t.ox) / t.s), y = Math.floor((m[1] - t.oy) / t.s);
      st.hover = inside && x >= 0 && y >= 0 && x < self.w && y < self.h ? [x, y] : null;
      self.readout();
      self.drawAll();
    });
    function end() { drag = null; }
    v.canvas.addEventListener("pointerup", end);
    v.canvas.addEventListener("pointercancel", end);
    area.addEventListener("pointerleave", function () {
      if (!drag) { v.hovering = false; st.hover = null; self.readout(); self.drawAll(); }
    });
    v.canvas.addEventListener("dblclick", function () { self.zoomTo(1); });
    v.canvas.addEventListener("mouseenter", function () { active = self; });
  };

  Viewer.prototype.setEv = function (ev) {
    this.state.ev = Math.max(MIN_EV, Math.min(MAX_EV, Math.round(ev * 2) / 2));
    this.drawAll();
  };

  Viewer.prototype.show = function (k) {           // the flip-book: layer k of the flip list as A
    if (k < 0 || k >= this.flip.length) return;
    this.state.a = this.flip[k];
    this.state.mode = "flip";
    this.drawAll();
  };

  Viewer.prototype.key = function (e) {
    var st = this.state, i = this.flip.indexOf(st.a);
    if (e.key >= "1" && e.key <= "9") this.show(Number(e.key) - 1);
    else if (e.key === "ArrowRight" || e.key === "ArrowDown") this.show((i + 1) % this.flip.length);
    else if (e.key === "ArrowLeft" || e.key === "ArrowUp") this.show((i - 1 + this.flip.length) % this.flip.length);
    else if (e.key === " ") { var a = st.a; st.a = st.b; st.b = a; this.drawAll(); }
    else if (e.key === "e") this.setEv(st.ev + 0.5);
    else if (e.key === "E") this.setEv(st.ev - 0.5);
    else if (e.key === "0") { this.setEv(this.cfg.ev); this.zoomTo(1); }
    else if (e.key === "+" || e.key === "=") this.step(1);
    else if (e.key === "-") this.step(-1);
    else if (e.key === "s" || e.key === "d" || e.key === "f" || e.key === "a") {
      st.mode = {s: "slider", d: "diff", f: "flip", a: "signed"}[e.key]; this.drawAll();
    }
    else return false;
    return true;
  };

  Viewer.prototype.controls = function () {
    var self = this, r = this.root, st = this.state;
    var ev = r.querySelector("input.exposure");
    ev.addEventListener("input", function () { self.setEv(Number(ev.value)); });
    r.querySelectorAll("button[data-ev]").forEach(function (b) {
      b.addEventListener("click", function () { self.setEv(b.dataset.ev === "reset" ? self.cfg.ev : st.ev + Number(b.dataset.ev)); });
    });
    r.querySelectorAll("button[data-zoom]").forEach(function (b) {
      b.addEventListener("click", function () {
        var z = b.dataset.zoom;
        if (z === "in") self.step(1); else if (z === "out") self.step(-1); else self.zoomTo(Number(z));
      });
    });
    r.querySelectorAll("button[data-mode]").forEach(function (b) {
      b.addEventListener("click", function () { st.mode = b.dataset.mode; self.drawAll(); });
    });
    r.querySelector("select.tone").addEventListener("change", function (e) { st.tone = e.target.value; self.drawAll(); });
    r.querySelector("select.curve").addEventListener("change", function (e) { st.curve = e.target.value; self.drawAll(); });
    r.querySelector("input.gamma").addEventListener("input", function (e) {
      var g = Number(e.target.value);
      if (isFinite(g) && g >= 0.2 && g <= 5) { st.gamma = g; st.curve = "gamma"; self.drawAll(); }
    });
    r.querySelector("input.offset").addEventListener("input", function (e) {
      var o = Number(e.target.value);
      if (isFinite(o) && Math.abs(o) <= 1) { st.offset = o; self.drawAll(); }
    });
    r.querySelectorAll("button[data-flip-ev]").forEach(function (b) {
      b.addEventListener("click", function () { st.tone = "aces"; self.setEv(Number(b.dataset.flipEv)); });
    });
    r.querySelector("select.sel-a").addEventListener("change", function (e) { st.a = e.target.value; self.drawAll(); });
    r.querySelector("select.sel-b").addEventListener("change", function (e) { st.b = e.target.value; self.drawAll(); });
    r.querySelectorAll(".fb button[data-layer]").forEach(function (b) {
      b.addEventListener("click", function () { self.show(self.flip.indexOf(b.dataset.layer)); });
    });
    r.querySelectorAll("button[data-maps]").forEach(function (b) {
      b.addEventListener("click", function () {
        r.dataset.maps = b.dataset.maps;
        r.querySelectorAll("button[data-maps]").forEach(function (o) { o.classList.toggle("on", o === b); });
      });
    });
    r.addEventListener("mouseenter", function () { active = self; });
  };

  var active = null, viewers = {};
  document.addEventListener("keydown", function (e) {
    var t = e.target && e.target.tagName, range = t === "INPUT" && e.target.type === "range";
    if ((TEXT_TAGS[t] && !range) || (e.target && e.target.isContentEditable) || e.ctrlKey || e.metaKey || e.altKey) return;
    if (range && /^(Arrow|Page|Home|End)/.test(e.key)) return;      // the slider's own keys
    if ((e.key === " " || e.key === "Enter") && PRESS_TAGS[t]) return;  // a focused button or link: it is pressed
    if (active && active.key(e)) e.preventDefault();
  });
  var all = [];
  document.querySelectorAll(".viewer[data-viewer]").forEach(function (root) {
    var v = new Viewer(root);
    viewers[root.id] = v;
    if (!active) active = v;
    all.push(v.load());
  });
  window.ssctViewers = viewers;
  Promise.all(all).then(function () { document.body.dataset.ready = "1"; },
                        function (err) { document.body.dataset.ready = "error"; throw err; });
})();
