// The label page's rules (web/js/rules.js): the answer-time floor, minimum viewing, when the
// server's progress is current, and the lines that count answers on their way.
import assert from "node:assert/strict";
import { test } from "node:test";

import { MIN_SHOWN_MS, answerCheck, progressIsCurrent, progressLine, syncLine } from "../../web/js/rules.js";

test("a press within the floor is a double press, on every batch", () => {
  assert.equal(MIN_SHOWN_MS, 300);
  for (const choice of ["left", "right", "equal", "skip"]) {
    assert.equal(answerCheck({ shown: true, shownForMs: 66, viewed: true, choice }), "early");
    assert.equal(answerCheck({ shown: true, shownForMs: 300, viewed: true, choice }), "take");
  }
});

test("minimum viewing holds every answer but can't tell", () => {
  const at = { shown: true, shownForMs: 1000, viewed: false };
  assert.equal(answerCheck({ ...at, choice: "left" }), "locked");
  assert.equal(answerCheck({ ...at, choice: "equal" }), "locked");
  assert.equal(answerCheck({ ...at, choice: "skip" }), "take");
  assert.equal(answerCheck({ ...at, shown: false, choice: "skip" }), "none");
});

test("progress counted while an answer was on its way does not replace an earlier count", () => {
  const quiet = { sentBefore: 2, sentAfter: 2, inFlightBefore: null, inFlightAfter: null, havePrevious: true };
  assert.equal(progressIsCurrent(quiet), true);
  assert.equal(progressIsCurrent({ ...quiet, sentAfter: 3 }), false);
  assert.equal(progressIsCurrent({ ...quiet, inFlightBefore: "r1" }), false);
  assert.equal(progressIsCurrent({ ...quiet, inFlightAfter: "r1" }), false);
});

test("with no count yet, one is shown unless an answer's own count came meanwhile", () => {
  const first = { sentBefore: 0, sentAfter: 0, inFlightBefore: "r1", inFlightAfter: "r1", havePrevious: false };
  assert.equal(progressIsCurrent(first), true);
  assert.equal(progressIsCurrent({ ...first, sentAfter: 1 }), false);
});

test("answers in the outbox count as yours, never beyond your share", () => {
  const p = { mine: 2, open_for_me: 4, done_pairs: 1, n_pairs: 6 };
  assert.deepEqual(progressLine(p, 1), { mine: 3, total: 6,
    text: "your answers: 3 of 6 · batch: 1 of 6 pairs complete" });
  assert.equal(progressLine(p, 9).mine, 6);
});

test("the footer says where the answers are", () => {
  assert.equal(syncLine(0, false), "all answers saved");
  assert.equal(syncLine(0, true), "all answers saved");
  assert.equal(syncLine(1, false), "saving 1 answer…");
  assert.equal(syncLine(3, true), "3 answers kept in this browser until the server is back");
});
