// Labels waiting to reach the server. Each keeps its request id across retries (the server records
// a request id once), and the queue is saved in localStorage, so neither a network hiccup nor a
// reload loses or duplicates a label.
import { ApiError } from "./api.js";

export class Outbox {
  // `api.postLabel(item)` sends one; `storage` is a Web Storage (the page's localStorage);
  // `retryMs` the first wait after a network error (it doubles up to 16 times that).
  constructor({ api, storageKey, onSent, onError, onStatus, storage = globalThis.localStorage, retryMs = 500 }) {
    this.api = api;
    this.key = storageKey;
    this.storage = storage;
    this.onSent = onSent;
    this.onError = onError;
    this.onStatus = onStatus;
    this.items = JSON.parse(storage.getItem(this.key) || "[]");
    this.inFlight = null; // request_id being sent
    this.sending = false;
    this.retryMs = retryMs;
    this.delay = retryMs;
    this.wake = null; // ends the wait before the next try
    this.idleWaiters = [];
  }

  // Try again now, not after the backoff (the browser says it is back online).
  retryNow() {
    this.delay = this.retryMs;
    this.wake?.();
  }

  save() { this.storage.setItem(this.key, JSON.stringify(this.items)); }
  get size() { return this.items.length; }
  has(comparisonId) { return this.items.some((x) => x.comparison_id === comparisonId); }

  push(item) {
    this.items.push(item);
    this.save();
    this.flush();
  }

  // The newest label, if it has not started on its way to the server (for a local undo).
  takeLast() {
    const last = this.items[this.items.length - 1];
    if (!last || last.request_id === this.inFlight) return null;
    this.items.pop();
    this.save();
    this.onStatus?.(this);
    return last;
  }

  idle() {
    if (!this.items.length && !this.sending) return Promise.resolve();
    return new Promise((resolve) => this.idleWaiters.push(resolve));
  }

  async flush() {
    if (this.sending) return;
    this.sending = true;
    this.onStatus?.(this);
    while (this.items.length) {
      const item = this.items[0];
      this.inFlight = item.request_id;
      try {
        const resp = await this.api.postLabel(item);
        this.delay = this.retryMs;
        this.items.shift();
        this.save();
        this.onSent?.(resp, item);
      } catch (e) {
        if (e instanceof ApiError) { // the server refused it: retrying cannot help
          this.items.shift();
          this.save();
          this.onError?.(e, item);
        } else {
          this.inFlight = null;
          this.onStatus?.(this, e);
          const wait = this.delay;
          this.delay = Math.min(this.delay * 2, 16 * this.retryMs);
          await new Promise((r) => {
            const timer = setTimeout(r, wait);
            this.wake = () => { clearTimeout(timer); r(); };
          });
          this.wake = null;
        }
      }
      this.inFlight = null;
      this.onStatus?.(this);
    }
    this.sending = false;
    this.onStatus?.(this);
    this.idleWaiters.splice(0).forEach((r) => r());
  }
}
