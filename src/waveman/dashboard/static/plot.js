// WaveMan dashboard: axes, ticks, colour bars and heat maps on a 2-D canvas. Plain JS, no build step.
// Every label drawn is also recorded in the `labels` object passed in, so the browser tests can
// check what an axis says without reading pixels.
"use strict";
window.WavePlot = (function () {
  // viridis anchors, interpolated to a 256-entry table
  const VIRIDIS = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const LUT = new Uint8ClampedArray(256 * 3);
  for (let i = 0; i < 256; i++) {
    const p = i / 255 * (VIRIDIS.length - 1), k = Math.min(Math.floor(p), VIRIDIS.length - 2), f = p - k;
    for (let c = 0; c < 3; c++) LUT[i * 3 + c] = VIRIDIS[k][c] * (1 - f) + VIRIDIS[k + 1][c] * f;
  }
  const viridis = (q) => { const v = Math.max(0, Math.min(255, Math.round(q * 255))) * 3; return `rgb(${LUT[v]},${LUT[v + 1]},${LUT[v + 2]})`; };
  const AXIS = "#8b95a3", GRID = "rgba(255,255,255,0.07)", FONT = "10px sans-serif", TITLE = "11px sans-serif";

  // Ticks at a step of 1, 1.5, 2, 2.5, 3, 4 or 5 x 10^k giving 3 to `most` ticks. A step that puts
  // both ends of the axis on ticks comes first; else the smallest of 1, 2, 2.5, 5 x 10^k that fits,
  // plus the ends themselves (a tick too near an end gives way): the axis always labels its range.
  function ticks(lo, hi, most = 6) {
    if (!(hi > lo)) return { step: 1, values: [lo] };
    const steps = [], e0 = Math.floor(Math.log10(hi - lo));
    for (let e = e0 - 2; e <= e0 + 1; e++)
      for (const m of [1, 1.5, 2, 2.5, 3, 4, 5]) steps.push({ s: m * Math.pow(10, e), plain: [1, 2, 2.5, 5].includes(m) });
    const n = (s) => Math.floor(hi / s + 1e-9) - Math.ceil(lo / s - 1e-9) + 1;
    const on = (v, s) => Math.abs(v / s - Math.round(v / s)) < 1e-6;
    const fits = steps.filter((c) => n(c.s) >= 3 && n(c.s) <= most);
    const exact = fits.find((c) => on(lo, c.s) && on(hi, c.s));
    const pick = exact || fits.find((c) => c.plain) || fits[0];
    const step = pick ? pick.s : (hi - lo) / 2;
    let values = [];
    for (let k = Math.ceil(lo / step - 1e-9); k * step <= hi + 1e-9 * step; k++) values.push(k * step);
    if (!exact) values = [lo, ...values.filter((v) => v - lo > 0.6 * step && hi - v > 0.6 * step), hi];
    return { step, values };
  }
  function fmt(v, step) {  // as many decimals as the step needs (an axis end off the step: up to 2)
    if (Math.abs(v / step - Math.round(v / step)) > 1e-6) return String(Number(v.toFixed(2)));
    let d = 0;
    while (d < 3 && Math.abs(step * 10 ** d - Math.round(step * 10 ** d)) > 1e-6) d++;
    const s = (Math.abs(v) < step * 1e-6 ? 0 : v).toFixed(d);
    return s === "-0" ? "0" : s;
  }

  // A box {x, y, w, h} with value axes xa, ya ({lo, hi, title}): frame, grid, ticks, labels.
  function axes(ctx, box, xa, ya, labels) {
    const rec = labels || {};
    rec.x = []; rec.y = []; rec.xTitle = xa.title; rec.yTitle = ya.title;
    ctx.save();
    ctx.strokeStyle = AXIS; ctx.fillStyle = AXIS; ctx.font = FONT; ctx.lineWidth = 1;
    ctx.strokeRect(box.x - 0.5, box.y - 0.5, box.w + 1, box.h + 1);
    const tx = ticks(xa.lo, xa.hi, xa.most || 6), ty = ticks(ya.lo, ya.hi, ya.most || 6);
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    for (const v of tx.values) {
      const px = box.x + (v - xa.lo) / (xa.hi - xa.lo) * box.w, s = fmt(v, tx.step);
      if (xa.grid) { ctx.strokeStyle = GRID; ctx.beginPath(); ctx.moveTo(px, box.y); ctx.lineTo(px, box.y + box.h); ctx.stroke(); ctx.strokeStyle = AXIS; }
      ctx.beginPath(); ctx.moveTo(px, box.y + box.h); ctx.lineTo(px, box.y + box.h + 4); ctx.stroke();
      ctx.fillText(s, px, box.y + box.h + 5); rec.x.push(s);
    }
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (const v of ty.values) {
      const py = box.y + box.h - (v - ya.lo) / (ya.hi - ya.lo) * box.h, s = fmt(v, ty.step);
      if (ya.grid) { ctx.strokeStyle = GRID; ctx.beginPath(); ctx.moveTo(box.x, py); ctx.lineTo(box.x + box.w, py); ctx.stroke(); ctx.strokeStyle = AXIS; }
      ctx.beginPath(); ctx.moveTo(box.x - 4, py); ctx.lineTo(box.x, py); ctx.stroke();
      ctx.fillText(s, box.x - 6, py); rec.y.push(s);
    }
    ctx.font = TITLE; ctx.fillStyle = "#b8c0cc"; ctx.textAlign = "center"; ctx.textBaseline = "bottom";
    ctx.fillText(xa.title, box.x + box.w / 2, ctx.canvas.height - 1);
    ctx.translate(11, box.y + box.h / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "middle";
    ctx.fillText(ya.title, 0, 0);
    ctx.restore();
    return rec;
  }

  // A vertical colour bar in box; colour(q) for q in 0..1 bottom to top; ticks [{q, text}].
  function colourBar(ctx, box, colour, tickList, title, labels) {
    const rec = labels || {};
    rec.bar = []; rec.barTitle = title;
    ctx.save();
    for (let py = 0; py < box.h; py++) { ctx.fillStyle = colour(1 - py / (box.h - 1)); ctx.fillRect(box.x, box.y + py, box.w, 1); }
    ctx.strokeStyle = AXIS; ctx.strokeRect(box.x - 0.5, box.y - 0.5, box.w + 1, box.h + 1);
    ctx.fillStyle = AXIS; ctx.font = FONT; ctx.textAlign = "left"; ctx.textBaseline = "middle";
    for (const t of tickList) {
      const py = box.y + box.h - t.q * box.h;
      ctx.beginPath(); ctx.moveTo(box.x + box.w, py); ctx.lineTo(box.x + box.w + 3, py); ctx.stroke();
      ctx.fillText(t.text, box.x + box.w + 5, py); rec.bar.push(t.text);
    }
    if (title) {
      ctx.font = TITLE; ctx.fillStyle = "#b8c0cc"; ctx.textAlign = "center";
      ctx.translate(ctx.canvas.width - 7, box.y + box.h / 2); ctx.rotate(-Math.PI / 2); ctx.fillText(title, 0, 0);
    }
    ctx.restore();
    return rec;
  }
  // ticks of a linear bar from lo to hi
  function linearBarTicks(lo, hi) {
    const t = ticks(lo, hi, 5);
    return t.values.map((v) => ({ q: (v - lo) / (hi - lo || 1), text: fmt(v, t.step) }));
  }

  // Rows x cols of 0..255 values (row 0 at the bottom) stretched over box, viridis-coloured.
  function heat(ctx, box, rows, cols, valueAt) {
    const off = document.createElement("canvas");
    off.width = cols; off.height = rows;
    const octx = off.getContext("2d"), img = octx.createImageData(cols, rows);
    for (let r = 0; r < rows; r++) {
      for (let c = 0; c < cols; c++) {
        const k = ((rows - 1 - r) * cols + c) * 4, v = Math.max(0, Math.min(255, valueAt(r, c))) * 3;
        img.data[k] = LUT[v]; img.data[k + 1] = LUT[v + 1]; img.data[k + 2] = LUT[v + 2]; img.data[k + 3] = 255;
      }
    }
    octx.putImageData(img, 0, 0);
    ctx.save(); ctx.imageSmoothingEnabled = false; ctx.drawImage(off, box.x, box.y, box.w, box.h); ctx.restore();
  }

  // Size a canvas to its laid-out CSS size (so text is not stretched) and clear it.
  function fit(canvas) {
    const w = Math.round(canvas.clientWidth) || canvas.width, h = Math.round(canvas.clientHeight) || canvas.height;
    if (canvas.width !== w) canvas.width = w;
    if (canvas.height !== h) canvas.height = h;
    const ctx = canvas.getContext("2d");
    ctx.clearRect(0, 0, w, h);
    return ctx;
  }

  return { LUT, viridis, ticks, fmt, axes, colourBar, linearBarTicks, heat, fit };
})();
