// The dashboard's smoothed maximum: the paper's moving-average window over evaluation points.
export const WINDOW = 8;

// Max over the moving averages of `window` consecutive points (all points if fewer); null if none.
export function smoothedMax(values, window = WINDOW) {
  if (!values.length) return null;
  const w = Math.min(window, values.length);
  let best = -Infinity;
  for (let i = 0; i + w <= values.length; i++) {
    let sum = 0;
    for (let j = i; j < i + w; j++) sum += values[j];
    best = Math.max(best, sum / w);
  }
  return best;
}
