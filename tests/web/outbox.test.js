// The outbox (web/js/outbox.js): labels reach the server once each, in order, across network
// errors and reloads; a refused label is dropped and reported; undo takes back only an unsent one.
import assert from "node:assert/strict";
import { test } from "node:test";

import { ApiError, NetworkError } from "../../web/js/api.js";
import { Outbox } from "../../web/js/outbox.js";

// The Web Storage interface the page's localStorage offers, kept in memory.
class MemoryStorage {
  constructor() { this.map = new Map(); }
  getItem(k) { return this.map.has(k) ? this.map.get(k) : null; }
  setItem(k, v) { this.map.set(k, String(v)); }
}

// A label server: stores each request id once and answers with the count stored; `failures`
// network errors come first, and comparison ids in `refuse` get a 409.
function server({ failures = 0, refuse = [] } = {}) {
  const stored = new Map();
  const requests = [];
  return {
    stored, requests, failures,
    async postLabel(item) {
      requests.push(item.request_id);
      if (this.failures > 0) { this.failures -= 1; throw new NetworkError("server unreachable (Failed to fetch)"); }
      if (refuse.includes(item.comparison_id)) throw new ApiError(409, "not leased to you");
      if (!stored.has(item.request_id)) stored.set(item.request_id, item.choice);
      return { progress: { mine: stored.size } };
    },
  };
}

const label = (id, choice = "left") => ({ comparison_id: id, choice, request_id: `r${id}` });

function outbox(api, storage = new MemoryStorage(), extra = {}) {
  const seen = { sent: [], errors: [], statuses: [] };
  const box = new Outbox({
    api, storage, storageKey: "paws.outbox.1", retryMs: 5,
    onSent: (resp, item) => seen.sent.push([item.comparison_id, resp.progress.mine]),
    onError: (e, item) => seen.errors.push([item.comparison_id, e.status]),
    onStatus: (b, err) => seen.statuses.push([b.size, err ? err.constructor.name : null]),
    ...extra,
  });
  return { box, seen, storage };
}

test("labels are sent in order, once each, and the saved queue empties", async () => {
  const api = server();
  const { box, seen, storage } = outbox(api);
  box.push(label(1));
  box.push(label(2, "right"));
  assert.equal(JSON.parse(storage.getItem("paws.outbox.1")).length, 2); // saved before it is sent
  await box.idle();
  assert.deepEqual(seen.sent, [[1, 1], [2, 2]]);
  assert.deepEqual([...api.stored], [["r1", "left"], ["r2", "right"]]);
  assert.deepEqual(JSON.parse(storage.getItem("paws.outbox.1")), []);
  assert.equal(box.size, 0);
});

test("a network error keeps the label and retries it with the same request id", async () => {
  const api = server({ failures: 2 });
  const { box, seen } = outbox(api);
  box.push(label(7));
  await box.idle();
  assert.deepEqual(api.requests, ["r7", "r7", "r7"]);
  assert.deepEqual(seen.sent, [[7, 1]]);
  assert.ok(seen.statuses.some(([n, err]) => n === 1 && err === "NetworkError")); // the page goes offline
  assert.deepEqual(seen.statuses.at(-1), [0, null]);
});

test("a reload sends what the closed page had not", async () => {
  const storage = new MemoryStorage();
  const down = server({ failures: Infinity });
  const first = outbox(down, storage);
  first.box.push(label(3));
  first.box.push(label(4));
  await new Promise((r) => setTimeout(r, 20)); // still failing: nothing leaves the browser's store
  assert.equal(JSON.parse(storage.getItem("paws.outbox.1")).length, 2);
  const api = server();
  const second = outbox(api, storage); // the reloaded page, on the same storage
  assert.equal(second.box.size, 2);
  assert.ok(second.box.has(3) && second.box.has(4) && !second.box.has(5));
  second.box.flush();
  await second.box.idle();
  assert.deepEqual([...api.stored.keys()], ["r3", "r4"]);
  down.failures = 0; // the closed page's loop ends
  await first.box.idle();
});

test("a refused label is dropped and reported, the next one still goes", async () => {
  const api = server({ refuse: [5] });
  const { box, seen } = outbox(api);
  box.push(label(5));
  box.push(label(6));
  await box.idle();
  assert.deepEqual(seen.errors, [[5, 409]]);
  assert.deepEqual([...api.stored.keys()], ["r6"]);
  assert.equal(box.size, 0);
});

test("takeLast takes back the newest label unless it is on its way", async () => {
  const api = server({ failures: Infinity });
  const { box, storage } = outbox(api);
  box.push(label(1)); // in flight at once (and failing)
  box.push(label(2));
  assert.equal(box.takeLast().comparison_id, 2);
  assert.deepEqual(JSON.parse(storage.getItem("paws.outbox.1")).map((x) => x.comparison_id), [1]);
  assert.equal(box.takeLast(), null); // label 1 is being sent: the server may have it already
  assert.equal(box.size, 1);
  api.failures = 0;
  await box.idle();
  assert.deepEqual([...api.stored.keys()], ["r1"]);
});

test("the retry wait doubles and stops at 16 times the first", async () => {
  const api = server({ failures: 6 });
  const waits = [];
  const { box } = outbox(api);
  const realSetTimeout = globalThis.setTimeout;
  globalThis.setTimeout = (f, ms) => { waits.push(ms); return realSetTimeout(f, 0); };
  try {
    box.push(label(9));
    await box.idle();
  } finally {
    globalThis.setTimeout = realSetTimeout;
  }
  assert.deepEqual(waits, [5, 10, 20, 40, 80, 80]);
  assert.equal(box.delay, 5); // back to the first wait after a success
});

test("back online, the waiting label is sent at once, not after its backoff", async () => {
  const api = server({ failures: 1 });
  const storage = new MemoryStorage();
  const seen = { sent: [] };
  const box = new Outbox({
    api, storage, storageKey: "paws.outbox.1", retryMs: 60_000,
    onSent: (resp, item) => seen.sent.push(item.comparison_id),
  });
  box.push(label(1));
  while (api.requests.length < 1) await new Promise((r) => setTimeout(r, 1));
  await new Promise((r) => setTimeout(r, 5)); // now waiting a minute before the next try
  const t0 = Date.now();
  box.retryNow();
  await box.idle();
  assert.deepEqual(seen.sent, [1]);
  assert.ok(Date.now() - t0 < 5_000);
});
