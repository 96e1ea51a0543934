// A finished run replayed on its page: a scrubber over the run's time, play/pause and a speed;
// at time t the sample in force (the last one at or before t, as recorded) moves the robot's
// marker on the map and the plots' cursor (its distance in the lap being driven), and a
// readout shows t, lap, v, LTR and roll [deg] of that sample.
import { num } from "./api.js";
import { DEG } from "./laps.js";

const SHOWN = { t: (v) => num(v, 2), lap: (v) => String(v), v: (v) => num(v, 2), ltr: (v) => num(v, 3), theta: (v) => num(v * DEG, 2) };

// link3d: the Viser live view's replay of the same run at the same time (/viser/?run=ID&t=T).
export function runReplay({ box, scrub, playBtn, speedSel, readout, clock, link3d, runId, cursor }) {
  let trace = null;
  let t = 0, t0 = 0, t1 = 0;
  let playing = false, raf = 0, last = null;
  let engaged = false; // the plots' cursor follows the replay once the user scrubbed or played

  function show() {
    if (!trace) return;
    const s = trace.samples;
    const i = trace.indexAt(t);
    scrub.value = String(t);
    for (const td of readout.querySelectorAll("td[data-ch]")) {
      const ch = td.dataset.ch;
      const v = s[ch] ? s[ch][i] : null;
      td.dataset.value = v === null || v === undefined ? "" : String(v);
      td.textContent = v === null || v === undefined ? "–" : SHOWN[ch](v);
    }
    readout.dataset.index = String(i);
    readout.dataset.t = String(t);
    clock.textContent = `${num(t - t0, 2)} / ${num(t1 - t0, 2)} s`;
    link3d.href = `/viser/?run=${runId}&t=${s.t[i].toFixed(2)}`;
    cursor.setRobot({ x: s.x[i], y: s.y[i], heading: s.psi ? s.psi[i] : NaN });
    if (engaged) cursor.link.setCursorX(trace.distanceAt(i));
  }

  function setPlaying(on) {
    playing = on;
    playBtn.textContent = on ? "Pause" : "Play";
    box.dataset.playing = on ? "true" : "false";
    cancelAnimationFrame(raf);
    last = null;
    if (on) raf = requestAnimationFrame(frame);
  }

  // t advances by the real time between frames times the speed; the replay stops at the end.
  function frame(now) {
    if (!playing) return;
    if (last !== null) t = Math.min(t1, t + ((now - last) / 1000) * Number(speedSel.value));
    last = now;
    show();
    if (t >= t1) { setPlaying(false); return; }
    raf = requestAnimationFrame(frame);
  }

  scrub.addEventListener("input", () => { engaged = true; t = Number(scrub.value); last = null; show(); });
  playBtn.addEventListener("click", () => {
    if (!trace) return;
    engaged = true;
    if (!playing && t >= t1) t = t0; // from the start again
    setPlaying(!playing);
  });

  return {
    // A finished run's trace (RunTrace), or null for a live run (no replay while it drives).
    load(tr) {
      setPlaying(false);
      trace = tr && tr.t.length > 1 ? tr : null;
      box.hidden = !trace;
      if (!trace) { cursor.setRobot(null); return; }
      t0 = trace.t[0];
      t1 = trace.t[trace.t.length - 1];
      scrub.min = String(t0);
      scrub.max = String(t1);
      t = Math.min(Math.max(t, t0), t1);
      show();
    },
    get t() { return t; },
  };
}
