// What the study page says of a study's progress, from one GET /api/studies/{id} answer (pure,
// so a test can hold it to its rule): the bar's shares, the progress line's tail, and whether
// to ask again. The study's status decides: "running" is the only status that is running. A
// study marked completed (or stopped, incomplete) whose driver process is still alive (it
// writes the results file, Ray shuts down) is finishing, not running; the page asks again
// until the driver is gone, so its last answer is the one left on the page.
export const POLL_MS = 2000;

export function progressView(study) {
  const p = study.progress || { total: 0, done: 0, failed: 0 };
  const running = study.status === "running";
  const finishing = !running && Boolean(study.driver && study.driver.alive);
  const share = (n) => (p.total ? (100 * n) / p.total : 0);
  let note = "";
  if (running) note = `running, refreshing every ${POLL_MS / 1000} s`;
  else if (finishing) note = `${study.status}; its driver is finishing (the results file)`;
  return { done: share(p.done), failed: share(p.failed), note, poll: running || finishing };
}
