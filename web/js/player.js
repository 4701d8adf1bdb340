// Two clips played as one: the left video is the clock, the right one follows it; both loop.
export const SPEEDS = [0.25, 0.5, 1, 1.5, 2];

export function makeVideo(url, label) {
  const v = document.createElement("video");
  v.setAttribute("aria-label", label);
  v.muted = true;
  v.loop = true;
  v.playsInline = true;
  v.preload = "auto";
  v.src = url;
  v.load();
  return v;
}

function loaded(v) {
  if (v.readyState >= 3) return Promise.resolve();
  return new Promise((resolve, reject) => {
    v.addEventListener("canplay", resolve, { once: true });
    v.addEventListener("error", () => reject(new Error(`cannot load ${v.src.split("?")[0]}`)), { once: true });
  });
}

export class PairPlayer {
  constructor({ leftSlot, rightSlot, onTick }) {
    this.leftSlot = leftSlot;
    this.rightSlot = rightSlot;
    this.onTick = onTick;
    this.left = this.right = null;
    this.fps = 20;
    this.frames = 64;
    this.rate = 1;
    this.playing = true;
    this.seen = [0, 0];
    requestAnimationFrame(() => this.tick());
  }

  // Show two (usually preloaded) video elements; resolves when both can play.
  async show(left, right, { fps, frames }) {
    this.left?.pause();
    this.right?.pause();
    this.leftSlot.replaceChildren(left);
    this.rightSlot.replaceChildren(right);
    this.left = left;
    this.right = right;
    this.fps = fps;
    this.frames = frames;
    this.seen = [0, 0]; // how far each clip has played (s), for minimum viewing
    await Promise.all([loaded(left), loaded(right)]);
    if (this.left !== left) return false; // replaced meanwhile
    this.setRate(this.rate);
    this.restart();
    return true;
  }

  // Nothing on screen: stop both clips and take them out (the playing state stays as it was).
  clear() {
    this.left?.pause();
    this.right?.pause();
    this.left = this.right = null;
    this.leftSlot.replaceChildren();
    this.rightSlot.replaceChildren();
  }

  get duration() { return this.frames / this.fps; }

  // Both clips have played once through (frame stepping and seeking while paused do not count).
  playedThrough() {
    const end = this.duration - 1.5 / this.fps;
    return !!this.left && this.seen[0] >= end && this.seen[1] >= end;
  }

  track() {
    [this.left, this.right].forEach((v, i) => {
      if (!v || v.paused) return;
      const last = v.dataset.last === undefined ? v.currentTime : Number(v.dataset.last);
      // A jump back while playing is the loop starting over: the clip was played to its end.
      this.seen[i] = v.currentTime + 0.2 < last ? this.duration : Math.max(this.seen[i], v.currentTime);
      v.dataset.last = String(v.currentTime);
    });
  }

  tick() {
    const l = this.left, r = this.right;
    this.track();
    if (l && r && this.playing && !l.paused) {
      // Keep the follower within a frame of the clock (they drift apart over many loops).
      if (Math.abs(r.currentTime - l.currentTime) > 1 / this.fps) r.currentTime = l.currentTime;
      if (r.paused) r.play().catch(() => {});
    }
    this.onTick?.(this.frame());
    requestAnimationFrame(() => this.tick());
  }

  frame() {
    if (!this.left) return 0;
    return Math.min(this.frames - 1, Math.floor(this.left.currentTime * this.fps + 1e-3));
  }

  play() {
    this.playing = true;
    for (const v of [this.left, this.right]) v?.play().catch(() => {});
  }

  pause() {
    this.playing = false;
    for (const v of [this.left, this.right]) v?.pause();
    if (this.left && this.right) this.right.currentTime = this.left.currentTime;
  }

  toggle() { (this.playing ? this.pause() : this.play()); }

  restart() {
    for (const v of [this.left, this.right]) if (v) { v.currentTime = 0; v.dataset.last = "0"; }
    if (this.playing) this.play();
  }

  setRate(rate) {
    this.rate = rate;
    for (const v of [this.left, this.right]) if (v) v.playbackRate = rate;
  }

  faster(dir) {
    const i = SPEEDS.indexOf(this.rate);
    const j = Math.max(0, Math.min(SPEEDS.length - 1, (i < 0 ? 2 : i) + dir));
    this.setRate(SPEEDS[j]);
    return this.rate;
  }

  step(dir) {
    this.pause();
    const f = (this.frame() + dir + this.frames) % this.frames;
    // Aim at the middle of the frame so that rounding never lands on its neighbour.
    for (const v of [this.left, this.right]) if (v) { v.currentTime = (f + 0.5) / this.fps; delete v.dataset.last; }
  }
}
