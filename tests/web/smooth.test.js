// The dashboard's smoothed maximum (web/js/smooth.js), on examples worked by hand.
import assert from "node:assert/strict";
import { test } from "node:test";

import { WINDOW, smoothedMax } from "../../web/js/smooth.js";

test("the window is the paper's 8 evaluation points", () => {
  assert.equal(WINDOW, 8);
});

test("no points: no value", () => {
  assert.equal(smoothedMax([]), null);
});

test("fewer points than the window: their mean", () => {
  assert.equal(smoothedMax([0, 1]), 0.5);
  assert.equal(smoothedMax([0.2, 0.4, 0.9], 8), 0.5);
});

test("the best of the moving averages, not the best point", () => {
  // windows of 2: (0+1)/2, (1+0)/2, (0+0.6)/2, (0.6+0.8)/2 -> 0.7; the single best point is 1
  assert.ok(Math.abs(smoothedMax([0, 1, 0, 0.6, 0.8], 2) - 0.7) < 1e-12);
  // windows of 3 over 0..5: the last one, (3+4+5)/3
  assert.equal(smoothedMax([0, 1, 2, 3, 4, 5], 3), 4);
});

test("a window of one is the maximum", () => {
  assert.equal(smoothedMax([0.3, 0.9, 0.1], 1), 0.9);
});
