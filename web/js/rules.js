// The label page's rules, kept free of the DOM so that node --test can check them.

// An answer sooner than this after its pair appeared is the second half of a double press or of
// two quick key presses, not a judgement of that pair: the page ignores it (the server refuses it).
export const MIN_SHOWN_MS = 300;

// What to do with a press of an answer: "take" it; "early": ignore it, a double press; "locked":
// minimum viewing still holds the answer (the page points at the line that says why); "none":
// there is no pair to answer (loading, between pairs, an undo on its way).
export function answerCheck({ shown, shownForMs, viewed, choice }) {
  if (!shown) return "none";
  if (shownForMs < MIN_SHOWN_MS) return "early";
  if (!viewed && choice !== "skip") return "locked";
  return "take";
}

// Whether progress the server counted while a pairs request was out is worth showing: not when an
// answer arrived meanwhile (the answer's own count is newer), and, over an earlier count, not when
// one was on its way at either end (the count may or may not hold it). With no count yet it is
// shown anyway: at most one answer off, until that answer's own count comes. Answers waiting in
// the outbox are not on the server, so they do not spoil it.
export function progressIsCurrent({ sentBefore, sentAfter, inFlightBefore, inFlightAfter, havePrevious }) {
  return sentBefore === sentAfter && (!havePrevious || (!inFlightBefore && !inFlightAfter));
}

export function plural(n, word) { return `${n} ${word}${n === 1 ? "" : "s"}`; }

// The header's line: the server's counts plus the answers still waiting in this browser.
export function progressLine(p, unsent) {
  const total = p.mine + p.open_for_me;
  const mine = Math.min(total, p.mine + unsent);
  return { mine, total, text: `your answers: ${mine} of ${total} · batch: ${p.done_pairs} of ${p.n_pairs} pairs complete` };
}

// The footer's line about answers on their way; the same count the offline banner gives.
export function syncLine(unsent, offline) {
  if (!unsent) return "all answers saved";
  return offline ? `${plural(unsent, "answer")} kept in this browser until the server is back`
    : `saving ${plural(unsent, "answer")}…`;
}
