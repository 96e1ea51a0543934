// The run page's "Compare with" list (pure, so a test can hold it to its rule): the finished
// runs of the same track, best first. First the run's twin: same plant, laps and params (v_max
// is one of them), the other roll; a twin driven outside a study before one of a study, since
// a study's runs are many and alike and the user's own pair is the one meant. Then the other
// runs of the other roll, then those of the same roll; newest first within each group.

// Params as comparable text: keys sorted at every level, so {a, b} equals {b, a}.
function canonical(v) {
  if (Array.isArray(v)) return `[${v.map(canonical).join(",")}]`;
  if (v && typeof v === "object") return `{${Object.keys(v).sort().map((k) => `${JSON.stringify(k)}:${canonical(v[k])}`).join(",")}}`;
  return JSON.stringify(v === undefined ? null : v);
}

export function isTwin(run, other) {
  return other.id !== run.id && other.track_id === run.track_id && other.roll !== run.roll && other.plant === run.plant
    && other.laps_requested === run.laps_requested && canonical(other.params) === canonical(run.params);
}

// 0: a twin outside a study, 1: a twin of a study, 2: another run of the other roll, 3: the same roll.
export function choiceRank(run, other) {
  if (isTwin(run, other)) return other.study_id === null || other.study_id === undefined ? 0 : 1;
  return other.roll !== run.roll ? 2 : 3;
}

export function compareChoices(run, others) {
  return others.filter((r) => r.id !== run.id)
    .map((r) => ({ r, rank: choiceRank(run, r) }))
    .sort((x, y) => x.rank - y.rank || y.r.id - x.r.id)
    .map(({ r, rank }) => ({ ...r, twin: rank <= 1 }));
}
