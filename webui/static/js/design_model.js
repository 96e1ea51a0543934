// The track designer's document, apart from the page: the track being edited (segments or
// control points), the segments' exact chain of straights and arcs, the edits (add, insert,
// drag, delete), snapping, undo/redo history, and the cheap checks mirrored from the server's
// validator (controller.track); the full check is the server's (POST /api/tracks/check).

export const DEFAULT_WIDTH = 1.1;
// controller.track.geometry's closure tolerance of a segments track (CLOSE_POS_M, CLOSE_PSI_RAD).
export const CLOSE_POS_M = 0.01;
export const CLOSE_PSI_RAD = 1e-3;
const MIN_LENGTH_M = 0.01;

// A new, empty track of one kind: "points" (a closed spline through control points) or
// "segments" ([length_m, radius_m] pieces from the origin heading +x; radius 0 a straight).
export function newDoc(kind = "points") {
  return { kind, id: null, name: kind === "points" ? "new track" : "new segments track", description: null,
    width_m: DEFAULT_WIDTH, points: [], segments: [], wl: null, wr: null };
}

// The document of a stored (or imported) track: {name, data} as the API has them.
export function docFromTrack(name, data, id = null) {
  const kind = Array.isArray(data.segments) ? "segments" : "points";
  const doc = { ...newDoc(kind), id, name, description: data.description ?? null };
  doc.width_m = data.width_m ?? null;
  if (kind === "segments") doc.segments = data.segments.map(([l, r]) => [l, r]);
  else doc.points = data.points.map(([x, y]) => [x, y]);
  if (Array.isArray(data.w_left_m) && Array.isArray(data.w_right_m)) {
    doc.wl = [...data.w_left_m];
    doc.wr = [...data.w_right_m];
  }
  if (doc.width_m === null && !doc.wl) doc.width_m = DEFAULT_WIDTH;
  return doc;
}

// The API's body of a document (POST/PUT /api/tracks, /check, /export).
export function trackBody(doc) {
  const body = { name: doc.name };
  if (doc.description) body.description = doc.description;
  if (doc.wl) {
    body.w_left_m = doc.wl;
    body.w_right_m = doc.wr;
  } else {
    body.width_m = doc.width_m;
  }
  if (doc.kind === "segments") body.segments = doc.segments;
  else body.points = doc.points;
  return body;
}

export const copyDoc = (doc) => JSON.parse(JSON.stringify(doc));

export function itemCount(doc) {
  return doc.kind === "segments" ? doc.segments.length : doc.points.length;
}

// --- the segments' chain ------------------------------------------------------------------

// Every segment's start pose integrated in closed form (as track_from_segments does): nodes
// [{x, y, psi}] (one more than segments: the last is where the chain ends), and how far that
// end is from closing (gap in m, heading off by dpsi in rad, turns counted).
export function chain(segments) {
  const nodes = [{ x: 0, y: 0, psi: 0 }];
  for (const [l, r] of segments) {
    const n = nodes[nodes.length - 1];
    const [dx, dy] = arc(n.psi, curvature(r), l);
    nodes.push({ x: n.x + dx, y: n.y + dy, psi: n.psi + curvature(r) * l });
  }
  const end = nodes[nodes.length - 1];
  const turns = Math.round(end.psi / (2 * Math.PI));
  return { nodes, gap: Math.hypot(end.x, end.y), dpsi: end.psi - 2 * Math.PI * turns };
}

const curvature = (r) => (r === 0 ? 0 : 1 / r);

function arc(psi0, k, l) {
  if (Math.abs(k) < 1e-12) return [l * Math.cos(psi0), l * Math.sin(psi0)];
  return [(Math.sin(psi0 + k * l) - Math.sin(psi0)) / k, (Math.cos(psi0) - Math.cos(psi0 + k * l)) / k];
}

// Points along segment i of a chain, about every `step` m (arcs drawn as they are).
export function segmentPath(segments, nodes, i, step = 0.05) {
  const [l, r] = segments[i];
  const n0 = nodes[i];
  const k = curvature(r);
  const count = k === 0 ? 1 : Math.max(2, Math.ceil(l / step));
  const out = [];
  for (let j = 0; j <= count; j++) {
    const [dx, dy] = arc(n0.psi, k, (l * j) / count);
    out.push([n0.x + dx, n0.y + dy]);
  }
  return out;
}

// The length of segment i that brings its end nearest the pointer p (dragging its end handle):
// along the heading for a straight, the swept angle round its centre for an arc.
export function lengthTowards(segments, nodes, i, p) {
  const [, r] = segments[i];
  const n0 = nodes[i];
  let l;
  if (r === 0) {
    l = (p[0] - n0.x) * Math.cos(n0.psi) + (p[1] - n0.y) * Math.sin(n0.psi);
  } else {
    const cx = n0.x - r * Math.sin(n0.psi);
    const cy = n0.y + r * Math.cos(n0.psi);
    let phi = Math.atan2(p[1] - cy, p[0] - cx) - Math.atan2(n0.y - cy, n0.x - cx);
    if (r < 0) phi = -phi; // a right turn sweeps clockwise
    phi = ((phi % (2 * Math.PI)) + 2 * Math.PI) % (2 * Math.PI);
    l = Math.abs(r) * phi;
  }
  return Math.max(MIN_LENGTH_M, l);
}

// --- edits (each mutates the document; the page keeps the history) -------------------------

export function snap(v, step) {
  return step > 0 ? Math.round(v / step) * step : v;
}

export const round6 = (v) => Math.round(v * 1e6) / 1e6;

// Where a new control point p goes: with fewer than 3 points, or `append`, at the end; else
// into the edge of the closed polygon where it adds the least length (the cheapest insertion:
// clicking round a track in order keeps the order, and a click beside an edge splits it).
export function insertIndex(points, p, append = false) {
  if (append || points.length < 3) return points.length;
  const d = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
  let best = points.length;
  let bestCost = Infinity;
  for (let i = 0; i < points.length; i++) {
    const a = points[i];
    const b = points[(i + 1) % points.length];
    const cost = d(a, p) + d(p, b) - d(a, b);
    if (cost < bestCost - 1e-12) { bestCost = cost; best = i + 1; }
  }
  return best;
}

// Insert control point p at index i; per-point widths (a file's) take their neighbours' mean.
export function insertPoint(doc, i, p) {
  doc.points.splice(i, 0, [round6(p[0]), round6(p[1])]);
  if (doc.wl) {
    const n = doc.wl.length;
    const mean = (w) => (n ? (w[(i - 1 + n) % n] + w[i % n]) / 2 : DEFAULT_WIDTH / 2);
    doc.wl.splice(i, 0, mean(doc.wl));
    doc.wr.splice(i, 0, mean(doc.wr));
  }
}

export function removeItem(doc, i) {
  if (doc.kind === "segments") {
    doc.segments.splice(i, 1);
  } else {
    doc.points.splice(i, 1);
    if (doc.wl) { doc.wl.splice(i, 1); doc.wr.splice(i, 1); }
  }
}

// Segment presets the toolbar inserts: a 1 m straight, a quarter turn of radius 1 m.
export function presetSegment(kind) {
  if (kind === "left") return [round6(Math.PI / 2), 1.0];
  if (kind === "right") return [round6(Math.PI / 2), -1.0];
  return [1.0, 0.0];
}

// --- the cheap checks ---------------------------------------------------------------------

// The first problem the page can see without the server (null: ask the server), in the
// validator's words where it has them.
export function cheapProblem(doc) {
  if (!doc.name || !doc.name.trim()) return "track: 'name' must be a non-empty string";
  if (!doc.wl && !(Number.isFinite(doc.width_m) && doc.width_m > 0)) return "track: 'width_m' must be a positive number";
  if (doc.kind === "points") {
    if (doc.points.length < 4) {
      return `a closed spline needs at least 4 distinct points, got ${doc.points.length}: click to add points`;
    }
    return null;
  }
  if (!doc.segments.length) return "no segments yet: add straights and arcs";
  const bad = doc.segments.findIndex(([l]) => !(l > 0));
  if (bad >= 0) return `segment ${bad} has length ${doc.segments[bad][0]} m; lengths must be positive`;
  const { gap, dpsi } = chain(doc.segments);
  if (gap > CLOSE_POS_M || Math.abs(dpsi) > CLOSE_PSI_RAD) {
    return `track is not closed: the segments end ${gap.toFixed(3)} m from the start with heading `
      + `${dpsi >= 0 ? "+" : ""}${((dpsi * 180) / Math.PI).toFixed(2)} deg off`;
  }
  return null;
}

// --- history ------------------------------------------------------------------------------

// Undo and redo as whole-document snapshots (a track is small; an edit is one entry, a drag
// one entry however many moves it had).
export class History {
  constructor(limit = 200) {
    this.limit = limit;
    this.past = [];
    this.future = [];
  }

  record(doc) {
    this.past.push(copyDoc(doc));
    if (this.past.length > this.limit) this.past.shift();
    this.future = [];
  }

  undo(doc) {
    if (!this.past.length) return null;
    this.future.push(copyDoc(doc));
    return this.past.pop();
  }

  redo(doc) {
    if (!this.future.length) return null;
    this.past.push(copyDoc(doc));
    return this.future.pop();
  }
}
