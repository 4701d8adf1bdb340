// The labelling page: shows one pair, preloads the next, sends answers through the outbox.
// All the page knows is in `state`; handlers change it and call render(), the one function that
// writes the page. The body's data attributes are written for the browser tests, never read back.
import { ApiError, NetworkError, makeApi, tokenFromLink } from "./api.js";
import { Outbox } from "./outbox.js";
import { PairPlayer, SPEEDS, makeVideo } from "./player.js";
import { MIN_SHOWN_MS, answerCheck, plural, progressIsCurrent, progressLine, syncLine } from "./rules.js";

const $ = (id) => document.getElementById(id);
const SPEED_KEY = "paws.speed";
const BATCH_KEY = "paws.batch"; // the batch last opened here, for a bare /label
const HELP_KEY = "paws.seenHelp";
const EMPTY_TEXT = {
  finished: "This batch is finished: there is nothing left for you to label. Thank you!",
  waiting: "The remaining pairs are being labelled by other annotators; checking again shortly…",
  unavailable: "The remaining pairs have clips that failed to render; tell the study's admin.",
};

const state = {
  token: tokenFromLink("paws.token"),
  batchId: Number(new URLSearchParams(location.search).get("batch")) || null,
  batch: null, // BatchPublic of the open batch
  stopped: null, // {text, kind}: why the page cannot go on (no or bad token, no such batch)
  current: null, // the comparison on screen, with its two video elements
  playable: false, // both clips of `current` can play
  shownAt: null, // when they started (Date, for the label) ...
  shownTick: 0, // ... and on the monotonic clock (for the response time)
  early: false, // within MIN_SHOWN_MS of being shown: answers are ignored
  viewed: false, // both clips have played through once (always true without minimum viewing)
  queue: [], // leased comparisons not shown yet, each with preloaded videos
  history: [], // comparisons answered on this page, newest last (for undo)
  // Ids answered here: a `next` response sent before an answer reached the server may still list
  // that pair as held by us, and it must not come back.
  answered: new Set(),
  progress: null, // the server's ProgressPublic
  sent: 0, // answers the server has acknowledged on this page
  unsent: 0, // answers waiting in the outbox
  empty: null, // with nothing on screen: the server's state (finished, rendering, waiting, unavailable)
  message: null, // {text, kind}
  offline: false,
  storeDown: false, // offline because the server answered 503: it is up, its label store is not
  retryDelay: 2000, // ms before the next try while the server cannot be reached
  retryTimer: null, // the one waiting retry of `refill`
  refilling: false,
  refillAgain: false,
  undoing: false,
  helpOpen: false,
  speed: 1,
  frame: 0,
  nudgeUntil: 0, // a locked answer was pressed: the minimum-viewing line stands out until then
  pressed: null, // the answer button that shows the press
  refocus: null, // the answer button that had the focus when it answered: it gets it back
};

let outbox = null;
const api = makeApi({ token: state.token });
const player = new PairPlayer({
  leftSlot: $("left-slot"), rightSlot: $("right-slot"),
  onTick: (f) => {
    const viewed = state.viewed || (state.playable && player.playedThrough());
    if (f !== state.frame || viewed !== state.viewed) {
      state.frame = f;
      state.viewed = viewed;
      render();
    }
  },
});

// Write `value` to `el[key]` only when it differs (render runs on every frame tick).
function put(el, key, value) { if (el[key] !== value) el[key] = value; }
function putData(key, value) { put(document.body.dataset, key, String(value)); }

function render() {
  const s = state;
  const shown = !!s.current && s.playable && !s.undoing;
  const live = !s.stopped && !!outbox; // the page is labelling (not stopped, not loading)

  // header: progress, or what stands in for it
  const line = s.progress && progressLine(s.progress, s.unsent);
  put($("progress-bar"), "hidden", !line);
  if (line) {
    put($("progress-bar"), "max", Math.max(1, line.total));
    put($("progress-bar"), "value", line.mine);
  }
  put($("progress-text"), "textContent", line ? line.text : s.stopped ? "" : s.offline
    ? "progress unknown: the server cannot be reached" : "loading…");
  put($("batch-info"), "textContent", s.batch ? `batch ${s.batch.id}` : "");
  for (const el of document.querySelectorAll(".task-statement")) put(el, "textContent", s.batch?.task_statement || "");
  put($("task"), "hidden", !s.batch?.task_statement || !s.current);
  put($("help"), "open", s.helpOpen);

  // banners
  const msg = s.stopped || s.message || (live && !s.current && emptyMessage());
  put($("message"), "hidden", !msg);
  put($("message"), "textContent", msg ? msg.text : "");
  $("message").dataset.kind = msg ? msg.kind : "info";
  put($("offline"), "hidden", !(live && s.offline));
  put($("offline"), "textContent", live && s.offline ? offlineText() : "");

  // the pair, playback and the answers
  put($("stage"), "hidden", !s.current);
  put($("pair-info"), "textContent", s.current ? `pair #${s.current.position + 1}` : "");
  put($("frame"), "textContent", s.current && s.playable ? `frame ${s.frame + 1} / ${player.frames}` : "");
  put($("speed"), "value", String(s.speed));
  const minViewing = s.batch ? s.batch.min_viewing !== false : true;
  put($("viewing"), "hidden", !minViewing);
  $("viewing").classList.toggle("waiting", shown && !s.viewed);
  $("viewing").classList.toggle("nudge", Date.now() < s.nudgeUntil);
  for (const b of document.querySelectorAll(".answer")) {
    const off = !shown || (b.id !== "btn-skip" && !s.viewed);
    b.setAttribute("aria-disabled", String(off));
    b.classList.toggle("pressed", s.pressed === b.id);
  }
  if (s.refocus && shown) { // (only where the focus fell to the page when the stage hid)
    if (document.activeElement === document.body) $(s.refocus).focus();
    s.refocus = null;
  }

  // footer: undo and the answers on their way
  put($("footer"), "hidden", !live);
  $("btn-undo").setAttribute("aria-disabled", String(s.undoing));
  put($("sync"), "textContent", syncLine(s.unsent, s.offline));
  $("sync").dataset.kind = s.unsent ? "busy" : "ok";

  // for the tests
  putData("ready", shown && !s.early ? "1" : "0");
  putData("viewed", s.viewed ? "1" : "0");
  putData("comparison", s.current ? s.current.id : "");
  putData("state", s.stopped ? "stopped" : s.current ? "ok" : s.empty || "loading");
  putData("queued", s.queue.length);
  putData("unsent", s.unsent);
}

function emptyMessage() {
  if (state.empty === "rendering") {
    const c = state.batch?.clips;
    const count = c ? ` (${c.rendered} of ${c.rendered + c.pending + c.failed} rendered)` : "";
    return { text: `Clips are still being rendered${count}; pairs appear here as soon as they are ready…`, kind: "info" };
  }
  const text = EMPTY_TEXT[state.empty];
  return text ? { text, kind: state.empty === "finished" ? "done" : "info" } : null;
}

function offlineText() {
  const n = state.unsent;
  const kept = n ? `Your ${plural(n, "answer")} ${n === 1 ? "is" : "are"} kept in this browser and ` +
    "sent when it is back." : "Nothing of yours is waiting to be sent.";
  const where = state.storeDown ? "The label store is unavailable, retrying" : "The server cannot be reached";
  return state.current
    ? `${where}. You can go on with the ${plural(state.queue.length + 1, "pair")} already ` +
      `loaded. ${kept}`
    : `${where} and no more pairs are loaded here. ${kept} ` +
      `Trying again every ${Math.round(state.retryDelay / 1000)} s at most.`;
}

function setOffline(value, error = null) {
  state.offline = value;
  state.storeDown = Boolean(value && error?.status === 503);
  if (!value) state.retryDelay = 2000;
}

// Fetch pairs again in `ms`, unless a retry is already waiting (never two loops).
function retryLater(ms) {
  if (state.retryTimer) return;
  state.retryTimer = setTimeout(() => { state.retryTimer = null; refill(); }, ms);
}

function withVideos(comp) {
  comp.videos = comp.videos || [makeVideo(api.clipUrl(comp.left), "left clip"),
                                makeVideo(api.clipUrl(comp.right), "right clip")];
  return comp;
}

async function refill() {
  if (state.retryTimer) return; // a retry is already waiting: it fetches for this call too
  if (state.refilling) { state.refillAgain = true; return; } // run once more when this one is done
  state.refilling = true;
  state.refillAgain = false;
  try {
    const before = { sentBefore: state.sent, inFlightBefore: outbox.inFlight };
    const resp = await api.next(state.batchId, 3);
    if (progressIsCurrent({ ...before, sentAfter: state.sent, inFlightAfter: outbox.inFlight,
                            havePrevious: !!state.progress })) {
      state.progress = resp.progress;
    }
    const known = new Set([state.current?.id, ...state.queue.map((c) => c.id)]);
    for (const c of resp.comparisons) {
      // A pair answered here, or whose answer still waits in the outbox (say, from before a
      // reload), is held by us on the server until that answer arrives: never show it again.
      if (!known.has(c.id) && !state.answered.has(c.id) && !outbox.has(c.id)) state.queue.push(withVideos(c));
    }
    setOffline(false);
    if (!state.current && state.queue.length) await showNext();
    if (!state.current) {
      state.empty = resp.state;
      if (resp.state === "rendering") state.batch = (await api.batches()).find((b) => b.id === state.batchId) || state.batch;
      if (resp.state !== "finished") retryLater(2000);
    }
  } catch (e) {
    if (e instanceof NetworkError) {
      retryLater(state.retryDelay);
      state.retryDelay = Math.min(2 * state.retryDelay, 16000);
      setOffline(true, e);
    } else {
      state.message = { text: `Cannot load pairs: ${e.message}`, kind: "error" };
    }
  } finally {
    state.refilling = false;
    render();
    if (state.refillAgain) refill();
  }
}

async function showNext() {
  const comp = state.queue.shift();
  if (!comp) {
    state.current = null;
    state.playable = false;
    player.clear();
    render();
    refill();
    return;
  }
  await present(comp);
  refill(); // keep one pair preloaded behind this one
}

async function present(comp) {
  withVideos(comp);
  Object.assign(state, { current: comp, playable: false, early: true, shownAt: null, empty: null, message: null,
                         viewed: state.batch?.min_viewing === false, frame: 0 });
  render();
  try {
    const ok = await player.show(comp.videos[0], comp.videos[1], { fps: comp.left.fps, frames: comp.left.frames });
    if (!ok || state.current !== comp) return;
  } catch (e) {
    state.message = { text: `${e.message}; retrying…`, kind: "error" };
    comp.videos = null;
    render();
    setTimeout(() => { if (state.current === comp) present(comp); }, 2000);
    return;
  }
  Object.assign(state, { playable: true, shownAt: new Date(), shownTick: performance.now() });
  setTimeout(() => { if (state.current === comp) { state.early = false; render(); } }, MIN_SHOWN_MS);
  render();
}

function answer(choice) {
  const comp = state.current;
  const shownForMs = performance.now() - state.shownTick;
  const verdict = answerCheck({ shown: !!comp && state.playable && !state.undoing, shownForMs, viewed: state.viewed, choice });
  if (verdict === "locked") { // say why nothing happens: the line under the clips stands out
    state.nudgeUntil = Date.now() + 900;
    render();
    setTimeout(render, 950);
  }
  if (verdict !== "take") return;
  const focused = document.activeElement;
  state.refocus = focused?.classList.contains("answer") ? focused.id : null;
  outbox.push({
    comparison_id: comp.id, choice, request_id: crypto.randomUUID().replaceAll("-", ""),
    shown_at: state.shownAt.toISOString(), response_ms: Math.round(shownForMs),
  });
  state.unsent = outbox.size; // (a push while the outbox retries reports no status of its own)
  state.pressed = `btn-${choice}`;
  setTimeout(() => { state.pressed = null; render(); }, 150);
  state.answered.add(comp.id);
  state.history.push(comp);
  state.current = null;
  showNext();
}

const OFFLINE_UNDO = "Undo needs the server, which cannot be reached now; try again once it is back.";

async function undo() {
  if (state.undoing || !outbox) return;
  const local = state.history.length ? outbox.takeLast() : null;
  if (local) { // not sent yet: take it back here
    const comp = state.history.pop();
    state.answered.delete(comp.id);
    if (state.current) state.queue.unshift(state.current);
    await present(comp);
    return;
  }
  if (state.offline) {
    state.message = { text: OFFLINE_UNDO, kind: "info" };
    render();
    return;
  }
  state.undoing = true;
  render();
  try {
    await outbox.idle();
    const resp = await api.undo(state.batchId);
    state.progress = resp.progress;
    if (!resp.undone) {
      state.message = { text: "Nothing to undo.", kind: "info" };
      return;
    }
    state.history.pop();
    state.answered.delete(resp.undone.id);
    if (state.current && state.current.id !== resp.undone.id) state.queue.unshift(state.current);
    state.undoing = false;
    await present(withVideos(resp.undone));
  } catch (e) {
    if (e instanceof NetworkError) setOffline(true, e);
    state.message = { text: e instanceof NetworkError ? OFFLINE_UNDO : `Undo failed: ${e.message}`, kind: "error" };
  } finally {
    state.undoing = false;
    render();
  }
}

function setSpeed(rate) {
  state.speed = rate;
  player.setRate(rate);
  localStorage.setItem(SPEED_KEY, String(rate));
  render();
}

function stop(text, kind = "error") {
  state.stopped = { text, kind };
  render();
}

const KEYS = {
  ArrowLeft: () => answer("left"), ArrowRight: () => answer("right"),
  ArrowUp: () => answer("equal"), ArrowDown: () => answer("skip"),
  " ": () => player.toggle(), r: () => player.restart(), R: () => player.restart(),
  ",": () => player.step(-1), ".": () => player.step(1),
  "[": () => setSpeed(player.faster(-1)), "]": () => setSpeed(player.faster(1)),
  u: () => undo(), U: () => undo(), Backspace: () => undo(),
  "?": () => { state.helpOpen = !state.helpOpen; render(); },
};

function listen() {
  for (const choice of ["left", "right", "equal", "skip"]) {
    $(`btn-${choice}`).addEventListener("click", () => answer(choice));
  }
  $("btn-play").addEventListener("click", () => player.toggle());
  $("btn-restart").addEventListener("click", () => player.restart());
  $("btn-back").addEventListener("click", () => player.step(-1));
  $("btn-fwd").addEventListener("click", () => player.step(1));
  $("btn-undo").addEventListener("click", () => undo());
  $("help").addEventListener("toggle", (e) => {
    state.helpOpen = e.target.open;
    localStorage.setItem(HELP_KEY, "1");
  });
  // After a choice in the menu the keys belong to the page again, not to the menu.
  $("speed").addEventListener("change", (e) => { setSpeed(Number(e.target.value)); e.target.blur(); });
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const f = KEYS[e.key];
    if (!f) return;
    // The page's keys win over a focused control (the speed menu would take the arrows);
    // a held key's auto-repeat answers nothing more.
    e.preventDefault();
    if (!e.repeat) f();
  });
}

async function main() {
  state.helpOpen = !localStorage.getItem(HELP_KEY); // open on a first visit
  const saved = Number(localStorage.getItem(SPEED_KEY));
  if (SPEEDS.includes(saved)) { state.speed = saved; player.setRate(saved); }
  listen();
  render();
  if (!state.token) return stop("Open this page with the link you were given (it contains your token).");
  let batches;
  try {
    await api.startSession();
    batches = await api.batches();
  } catch (e) {
    return stop(e instanceof ApiError && e.status === 401 ? "Your token was not accepted; ask for a new link."
      : `Cannot reach the server: ${e.message}. Reload the page to try again.`);
  }
  if (!batches.length) return stop("There is no labelling batch yet.", "info");
  // A bare /label opens the batch this browser was labelling, while it is still open.
  const last = Number(localStorage.getItem(BATCH_KEY));
  state.batchId = state.batchId || (batches.some((b) => b.id === last) ? last : batches[0].id);
  state.batch = batches.find((b) => b.id === state.batchId) || null;
  if (!state.batch) return stop(`There is no batch ${state.batchId} to label here; open the link you were given again.`);
  localStorage.setItem(BATCH_KEY, String(state.batchId));
  window.addEventListener("online", () => outbox?.retryNow());
  outbox = new Outbox({
    api, storageKey: `paws.outbox.${state.batchId}.${state.token.slice(0, 8)}`,
    onSent: (resp) => {
      state.sent += 1;
      setOffline(false);
      state.progress = resp.progress;
      if (!state.current && state.retryTimer) { clearTimeout(state.retryTimer); state.retryTimer = null; refill(); }
    },
    onError: (e) => { state.message = { text: `An answer was refused: ${e.message}`, kind: "error" }; },
    onStatus: (box, err) => {
      state.unsent = box.size;
      if (err) setOffline(true, err);
      render();
    },
  });
  state.unsent = outbox.size;
  outbox.flush();
  render();
  await refill();
}

main();
