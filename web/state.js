// What the page holds: the request being edited, the runs shown, the one in flight.

export const state = {
  request: null, // the request the editor holds (parsed), or null while it does not parse
  current: null, // the run shown (or being streamed)
  pending: null, // a run sent but not answered yet: shown only once the service accepts it
  reference: null, // a kept run drawn under the next
  comparison: null, // [Run, ...] while a comparison is shown
  abort: null,
  stale: false, // the results shown are from before a refused request
  lastOil: {}, // E_u, η, T the last run reported: to prefill the other way of giving oil
  oilMemory: {}, // what the oil object held before a switch (its grade, say), to restore
};

export function shownRuns() {
  if (state.comparison) return state.comparison;
  return [state.reference, state.current].filter(Boolean);
}
