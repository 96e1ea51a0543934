// The run page's linked cursor: the four plots share one cursor and one x zoom (charts.js
// linkGroup); the track map shows where the reference (fastest) lap is at the cursor's
// distance, on a marker layer above the map, and hovering the map moves the plots' cursor to
// the nearest point of that lap; a readout lists every plotted lap's values at the cursor; the
// part of the lap the plots are zoomed on is highlighted on the map.
import { el } from "./api.js";
import { linkGroup } from "./charts.js";
import { CHANNELS, interp } from "./laps.js";
import { mapOverlay } from "./track_maps.js";

export const SYNC = "run";
export const CURSOR_COLOR = "#1f2933"; // the reference lap at the cursor's distance (a ring)
export const ROBOT_COLOR = "#c2185b";  // the robot at the replay's time (a dot with its heading)
export const ZOOM_COLOR = "rgba(242, 194, 0, 0.45)"; // the part of the lap the plots are zoomed on

// Readout columns: key, digits (values in view units: roll in degrees), the channels' digits
// as their plots' legends show them (laps.js CHANNELS).
const COLUMNS = [["t", 2], ...["v", "ltr", "theta", "a_y"].map((c) => [c, CHANNELS[c].digits])];

export function runCursor({ map, overlay, readout, where, resetBtn }) {
  const link = linkGroup(SYNC);
  const layer = mapOverlay(map, overlay);
  let ref = null;  // the reference lap's columns {s, x, y}
  let laps = [];   // plotted laps: [{k, color, cols}], cols with s, t and the channels
  let robot = null;

  function drawMarkers() {
    const s = link.cursorX;
    const markers = [];
    if (s !== null && ref && ref.s.length) markers.push({ x: interp(ref.s, ref.x, s), y: interp(ref.s, ref.y, s), color: CURSOR_COLOR, ring: true });
    if (robot) markers.push({ ...robot, color: ROBOT_COLOR, headingColor: "#6d0d33" });
    layer.draw(markers, zoomedPath());
    // where the markers are, in world metres, for readers of the page (and its tests)
    overlay.dataset.cursor = markers[0] && markers[0].ring ? `${markers[0].x},${markers[0].y}` : "";
    overlay.dataset.robot = robot ? `${robot.x},${robot.y}` : "";
  }

  // While the plots are zoomed: the reference lap between the zoom's distances, under the markers.
  function zoomedPath() {
    if (!link.zoomed || !ref) return [];
    const { min, max } = link.range;
    const x = [], y = [];
    for (let i = 0; i < ref.s.length; i++) if (ref.s[i] >= min && ref.s[i] <= max) { x.push(ref.x[i]); y.push(ref.y[i]); }
    return [{ x, y, color: ZOOM_COLOR, width: 12 }];
  }

  function renderReadout() {
    const s = link.cursorX;
    where.textContent = s === null ? "move over a plot or the map" : `${s.toFixed(2)} m into the lap`;
    where.dataset.s = s === null ? "" : String(s);
    readout.tBodies[0].replaceChildren(...laps.map(({ k, color, cols }) => {
      const inLap = s !== null && cols.s.length && s >= cols.s[0] - 1e-9 && s <= cols.s[cols.s.length - 1] + 1e-9;
      return el("tr", { dataset: { lap: String(k) } },
        el("td", {}, el("span", { class: "swatch", style: `background:${color}` }), `lap ${k}`),
        ...COLUMNS.map(([c, d]) => {
          const v = inLap ? interp(cols.s, cols[c], s) : null;
          return el("td", { class: "num", dataset: { ch: c, value: v === null ? "" : String(v) } }, v === null ? "–" : v.toFixed(d));
        }));
    }));
  }

  link.onCursor(() => { renderReadout(); drawMarkers(); });
  link.onZoom(() => { resetBtn.disabled = !link.zoomed; drawMarkers(); });
  resetBtn.addEventListener("click", () => link.resetZoom());

  // The map's nearest point of the reference lap (in pixels, as the user sees it).
  map.addEventListener("mousemove", (e) => {
    const s = layer.nearest(ref, e);
    if (s !== null) link.setCursorX(s);
  });
  map.addEventListener("mouseleave", () => link.setCursorX(null));

  return {
    link,
    // After the plots were drawn: the plotted laps and the reference lap (columns from RunTrace.lap).
    setLaps(plotted, reference) {
      laps = plotted;
      ref = reference;
      resetBtn.disabled = !link.zoomed;
      renderReadout();
      drawMarkers();
    },
    // After the map was drawn (its projection from trackMap).
    placeMap(view) { layer.place(view); drawMarkers(); },
    // The replay's robot: {x, y, heading} in world metres and rad, or null.
    setRobot(r) { robot = r; drawMarkers(); },
  };
}
