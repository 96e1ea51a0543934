// The track designer's SVG: the view (fit, zoom, pan, screen <-> world), the grid, and the
// drawing of a document: the road from the server's outline, the centre line (a segments
// track's exact chain, or a spline's control polygon), handles, problem spots, the raceline.
// World y points up; SVG's down, so every y is drawn negated.

import { chain, segmentPath } from "./design_model.js";

const NS = "http://www.w3.org/2000/svg";
const HANDLE_PX = 6;

function node(tag, attrs = {}) {
  const n = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) n.setAttribute(k, String(v));
  return n;
}

const fmt = (v) => (Math.round(v * 10000) / 10000).toString();
const pts = (list) => list.map(([x, y]) => `${fmt(x)},${fmt(-y)}`).join(" ");

export class DesignView {
  constructor(svg) {
    this.svg = svg;
    this.box = { x: -5, y: -4, w: 10, h: 8 }; // world box shown (y up)
    const defs = node("defs");
    this.grid = node("pattern", { id: "design-grid", patternUnits: "userSpaceOnUse" });
    this.gridPath = node("path", { fill: "none", stroke: "#dde3ea", "vector-effect": "non-scaling-stroke" });
    this.grid.append(this.gridPath);
    defs.append(this.grid);
    this.gridRect = node("rect", { fill: "url(#design-grid)" });
    this.axes = node("path", { stroke: "#b7c0cb", "vector-effect": "non-scaling-stroke", fill: "none" });
    this.layer = node("g");
    svg.append(defs, this.gridRect, this.axes, this.layer);
    this.apply();
  }

  // World [x, y] of a pointer event's client position, in the view the user saw then.
  toWorld(clientX, clientY) {
    const ctm = this.svg.getScreenCTM();
    if (!ctm) return [0, 0];
    const p = new DOMPoint(clientX, clientY).matrixTransform(ctm.inverse());
    return [p.x, -p.y];
  }

  pxPerM() {
    const ctm = this.svg.getScreenCTM();
    return ctm && ctm.a > 0 ? ctm.a : this.svg.clientWidth / this.box.w;
  }

  fit(list) {
    if (!list.length) list = [[-4, -3], [4, 3]];
    const xs = list.map((p) => p[0]);
    const ys = list.map((p) => p[1]);
    const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
    const pad = Math.max(1, 0.1 * Math.max(x1 - x0, y1 - y0));
    this.box = { x: x0 - pad, y: y0 - pad, w: x1 - x0 + 2 * pad, h: y1 - y0 + 2 * pad };
    this.apply();
  }

  zoom(factor, at) {
    const b = this.box;
    const w = Math.min(1e5, Math.max(0.2, b.w * factor));
    const s = w / b.w;
    this.box = { x: at[0] - (at[0] - b.x) * s, y: at[1] - (at[1] - b.y) * s, w, h: b.h * s };
    this.apply();
  }

  pan(dxPx, dyPx) {
    const k = this.pxPerM();
    this.box = { ...this.box, x: this.box.x - dxPx / k, y: this.box.y + dyPx / k };
    this.apply();
  }

  apply() {
    const b = this.box;
    this.svg.setAttribute("viewBox", `${fmt(b.x)} ${fmt(-(b.y + b.h))} ${fmt(b.w)} ${fmt(b.h)}`);
  }

  // The grid every `step` m (none when its lines would be under 4 px apart) and the axes.
  drawGrid(step) {
    const b = this.box;
    const k = this.pxPerM();
    const shown = step > 0 && step * k >= 4 ? step : 0;
    const big = Math.max(b.w, b.h) * 4;
    Object.entries({ x: b.x - big, y: -(b.y + b.h) - big, width: b.w + 2 * big, height: b.h + 2 * big })
      .forEach(([a, v]) => this.gridRect.setAttribute(a, fmt(v)));
    this.gridRect.style.display = shown ? "" : "none";
    if (shown) {
      this.grid.setAttribute("width", fmt(shown));
      this.grid.setAttribute("height", fmt(shown));
      this.gridPath.setAttribute("d", `M ${fmt(shown)} 0 L 0 0 0 ${fmt(shown)}`);
    }
    this.axes.setAttribute("d", `M ${fmt(b.x - big)} 0 H ${fmt(b.x + b.w + big)} M 0 ${fmt(-(b.y - big))} V ${fmt(-(b.y + b.h + big))}`);
  }

  // Everything of the document; `s` = {selected, outline, stale, spots, raceline, step}.
  draw(doc, s) {
    this.drawGrid(s.step);
    const r = HANDLE_PX / this.pxPerM();
    const g = node("g");
    if (s.outline) {
      const road = `M ${pts(s.outline.left)} Z M ${pts(s.outline.right)} Z`;
      g.append(node("path", { d: road, "fill-rule": "evenodd", fill: s.stale ? "#eef1f4" : "#e3e8ee", stroke: "none",
        class: "road" }));
      for (const side of ["left", "right"]) {
        g.append(node("polygon", { points: pts(s.outline[side]), fill: "none", stroke: "#6b7785",
          "vector-effect": "non-scaling-stroke", "stroke-width": 1.2, class: `edge-${side}` }));
      }
    }
    if (s.raceline) {
      g.append(node("polygon", { points: pts(s.raceline), fill: "none", stroke: "#d9822b", "stroke-width": 2,
        "vector-effect": "non-scaling-stroke", class: "raceline" }));
    }
    if (doc.kind === "segments") this.drawSegments(g, doc, s, r);
    else this.drawPoints(g, doc, s, r);
    for (const [x, y] of s.spots || []) {
      g.append(node("circle", { cx: fmt(x), cy: fmt(-y), r: fmt(2 * r), fill: "none", stroke: "#c0392b",
        "stroke-width": 2.5, "vector-effect": "non-scaling-stroke", class: "spot" }));
    }
    this.layer.replaceChildren(g);
  }

  drawPoints(g, doc, s, r) {
    const p = doc.points;
    if (p.length > 1) {
      const outlineShown = s.outline && !s.stale;
      g.append(node("polygon", { points: pts(p), fill: "none", stroke: outlineShown ? "#9aa6b2" : "#1f5a8a",
        "stroke-dasharray": "4 3", "vector-effect": "non-scaling-stroke", class: "control-polygon" }));
    }
    if (s.outline) {
      g.append(node("polygon", { points: pts(s.outline.center), fill: "none", stroke: "#1f5a8a", "stroke-width": 1.5,
        "vector-effect": "non-scaling-stroke", class: "centerline" }));
    }
    p.forEach(([x, y], i) => {
      g.append(node("circle", { cx: fmt(x), cy: fmt(-y), r: fmt(i === s.selected ? 1.4 * r : r),
        fill: i === 0 ? "#2e7d4f" : i === s.selected ? "#d9822b" : "#1f5a8a", stroke: "#fff",
        "stroke-width": 1.5, "vector-effect": "non-scaling-stroke", class: "handle", "data-handle": i }));
    });
  }

  drawSegments(g, doc, s, r) {
    const { nodes } = chain(doc.segments);
    doc.segments.forEach((_, i) => {
      const selected = i === s.selected;
      g.append(node("polyline", { points: pts(segmentPath(doc.segments, nodes, i)), fill: "none",
        stroke: selected ? "#d9822b" : doc.segments[i][1] === 0 ? "#1f5a8a" : "#3f7fb5", "stroke-width": selected ? 4 : 2,
        "vector-effect": "non-scaling-stroke", class: "segment", "data-segment": i }));
    });
    // The start (a square) and each segment's end, which drags that segment's length.
    g.append(node("rect", { x: fmt(-r), y: fmt(-r), width: fmt(2 * r), height: fmt(2 * r), fill: "#2e7d4f",
      class: "start" }));
    nodes.slice(1).forEach((n, i) => {
      g.append(node("circle", { cx: fmt(n.x), cy: fmt(-n.y), r: fmt(i === s.selected ? 1.4 * r : r),
        fill: i === s.selected ? "#d9822b" : "#1f5a8a", stroke: "#fff", "stroke-width": 1.5,
        "vector-effect": "non-scaling-stroke", class: "handle", "data-handle": i }));
    });
  }
}
