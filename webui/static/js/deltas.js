// One rule for every delta cell of the compare page (the paper's table, the runs' events, the
// matched-|a_y| reductions, LTR by kind): green ("better") where A beats B, red ("worse")
// where B does, by the metric's sense; "same" where the delta shows as zero. Higher is better
// for speeds, lateral acceleration (the same line driven faster through its corners) and an
// |LTR| reduction; lower for everything else: lap times, |CTE|, |LTR| and event counts.
const HIGHER_IS_BETTER = /speed|lateral_accel|reduction/;

export function betterSign(key) {
  return HIGHER_IS_BETTER.test(key) ? 1 : -1;
}

// delta: A - B (or a percentage of it; a reduction: B - A over B), shown with `digits` decimals.
export function deltaClass(key, delta, digits = 1) {
  if (delta === null || delta === undefined || !Number.isFinite(delta)) return "";
  if (Number(delta.toFixed(digits)) === 0) return "same";
  return delta * betterSign(key) > 0 ? "better" : "worse";
}
