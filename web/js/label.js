// The labelling page: shows one pair, preloads the next, sends answers through the outbox.
import { ApiError, NetworkError, makeApi, tokenFromLink } from "./api.js";
import { Outbox } from "./outbox.js";
import { PairPlayer, SPEEDS, makeVideo } from "./player.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const token = tokenFromLink("paws.token");
let batchId = Number(params.get("batch")) || null;

const KEYS = {
  ArrowLeft: () => answer("left"), ArrowRight: () => answer("right"),
  ArrowUp: () => answer("equal"), ArrowDown: () => answer("skip"),
  " ": () => player.toggle(), r: () => player.restart(), R: () => player.restart(),
  ",": () => player.step(-1), ".": () => player.step(1),
  "[": () => setSpeed(player.faster(-1)), "]": () => setSpeed(player.faster(1)),
  u: () => undo(), U: () => undo(), Backspace: () => undo(), "?": () => toggleHelp(),
};

const api = makeApi({ token });
const queue = []; // leased comparisons not shown yet, each with preloaded videos
const history = []; // comparisons answered on this page, newest last (for undo)
// Ids answered here: a `next` response sent before an answer reached the server may still list
// that pair as held by us, and it must not come back.
const answered = new Set();
let current = null;
let shownAt = null;
let refilling = false;
let lastProgress = null;
let outbox;
// One retry loop for fetching pairs, backing off while the server cannot be reached.
let retryTimer = null;
let retryDelay = 2000;
let offline = false;
let sentCount = 0; // answers the server has acknowledged on this page
let minViewing = true; // the batch's setting (BatchPublic.min_viewing)
let viewed = false; // both clips of the pair on screen have played through once
const SPEED_KEY = "paws.speed";

const player = new PairPlayer({
  leftSlot: $("left-slot"), rightSlot: $("right-slot"),
  onTick: (f) => {
    $("frame").textContent = current ? `frame ${f + 1} / ${player.frames}` : "";
    if (current && !viewed && shownAt && player.playedThrough()) {
      viewed = true;
      setReady(document.body.dataset.ready === "1");
    }
  },
});

function setMessage(text, kind = "info") {
  const el = $("message");
  el.textContent = text || "";
  el.dataset.kind = kind;
  el.hidden = !text;
}

// Minimum viewing: left, right and equal wait until both clips have played through once.
function setReady(ready) {
  document.body.dataset.ready = ready ? "1" : "0";
  const open = ready && viewed;
  for (const b of document.querySelectorAll(".answer")) b.disabled = b.id === "btn-skip" ? !ready : !open;
  $("viewing").hidden = !ready || viewed;
  document.body.dataset.viewed = viewed ? "1" : "0";
}

// With no pair on screen the clips, playback and answer buttons are hidden, not left empty.
function setEmpty(empty) {
  $("stage").hidden = empty;
  if (empty) {
    $("pair-info").textContent = "";
    $("frame").textContent = "";
  }
}

function setSpeed(rate) {
  $("speed").value = String(rate);
  player.setRate(rate);
  localStorage.setItem(SPEED_KEY, String(rate));
}

function plural(n, word) { return `${n} ${word}${n === 1 ? "" : "s"}`; }

function showOffline() {
  const el = $("offline");
  el.hidden = !offline;
  if (!offline) return;
  const n = outbox ? outbox.size : 0;
  const kept = n ? `Your ${plural(n, "answer")} ${n === 1 ? "is" : "are"} kept in this browser and ` +
    "sent when it is back." : "Nothing of yours is waiting to be sent.";
  el.textContent = current
    ? `The server cannot be reached. You can go on with the ${plural(queue.length + 1, "pair")} already ` +
      `loaded. ${kept}`
    : `The server cannot be reached and no more pairs are loaded here. ${kept} ` +
      `Trying again every ${Math.round(retryDelay / 1000)} s at most.`;
}

function setOffline(value) {
  offline = value;
  if (!value) retryDelay = 2000;
  showOffline();
}

// Fetch pairs again in `ms`, unless a retry is already waiting (never two loops).
function retryLater(ms) {
  if (retryTimer) return;
  retryTimer = setTimeout(() => { retryTimer = null; refill(); }, ms);
}

function showProgress(p) {
  if (p) lastProgress = p;
  p = lastProgress;
  if (!p) return;
  // Answers still in the outbox are counted as yours; the server counts them once they arrive.
  const mine = p.mine + (outbox ? outbox.size : 0);
  const mineTotal = p.mine + p.open_for_me;
  $("progress-bar").max = Math.max(1, mineTotal);
  $("progress-bar").value = Math.min(mineTotal, mine);
  $("progress-text").textContent =
    `your answers: ${Math.min(mine, mineTotal)} of ${mineTotal} · ` +
    `batch: ${p.done_pairs} of ${p.n_pairs} pairs complete`;
}

function withVideos(comp) {
  comp.videos = comp.videos || [makeVideo(api.clipUrl(comp.left), "left clip"),
                                makeVideo(api.clipUrl(comp.right), "right clip")];
  return comp;
}

function setQueued() { document.body.dataset.queued = String(queue.length); }

let refillAgain = false;

async function refill() {
  if (retryTimer) return; // a retry is already waiting: it fetches for this call too
  if (refilling) { refillAgain = true; return; } // run once more when this one is done
  refilling = true;
  refillAgain = false;
  try {
    const before = sentCount;
    const resp = await api.next(batchId, 3);
    // Progress counted before an answer arrived on the server is older than that answer's own.
    if (!outbox.size && !outbox.sending && sentCount === before) showProgress(resp.progress);
    const known = new Set([current?.id, ...queue.map((c) => c.id)]);
    for (const c of resp.comparisons) {
      // A pair answered here, or whose answer still waits in the outbox (say, from before a
      // reload), is held by us on the server until that answer arrives: never show it again.
      if (!known.has(c.id) && !answered.has(c.id) && !outbox.has(c.id)) queue.push(withVideos(c));
    }
    setQueued();
    setOffline(false);
    if (!current && queue.length) await showNext();
    if (!current) {
      setEmpty(true);
      const text = {
        finished: "This batch is finished: there is nothing left for you to label. Thank you!",
        rendering: "Clips are still being rendered; pairs appear here as soon as they are ready…",
        waiting: "The remaining pairs are being labelled by other annotators; checking again shortly…",
        unavailable: "The remaining pairs have clips that failed to render; tell the study's admin.",
      }[resp.state] || "";
      setMessage(text, resp.state === "finished" ? "done" : "info");
      document.body.dataset.state = resp.state;
      if (resp.state !== "finished") retryLater(2000);
    }
  } catch (e) {
    if (e instanceof NetworkError) {
      retryLater(retryDelay);
      retryDelay = Math.min(2 * retryDelay, 16000);
      if (!current) setEmpty(true);
      setOffline(true);
    } else {
      setMessage(`Cannot load pairs: ${e.message}`, "error");
    }
  } finally {
    refilling = false;
    if (refillAgain) refill();
  }
}

async function showNext() {
  const comp = queue.shift();
  setQueued();
  if (!comp) {
    current = null;
    setReady(false);
    player.clear();
    setEmpty(true);
    showOffline();
    refill();
    return;
  }
  await present(comp);
  refill(); // keep one pair preloaded behind this one
}

async function present(comp) {
  withVideos(comp);
  current = comp;
  viewed = !minViewing;
  shownAt = null;
  setReady(false);
  setEmpty(false);
  showOffline();
  setMessage("");
  document.body.dataset.comparison = String(comp.id);
  document.body.dataset.state = "ok";
  $("pair-info").textContent = `pair #${comp.position + 1}`;
  try {
    const ok = await player.show(comp.videos[0], comp.videos[1],
                                 { fps: comp.left.fps, frames: comp.left.frames });
    if (!ok || current !== comp) return;
  } catch (e) {
    setMessage(`${e.message}; retrying…`, "error");
    comp.videos = null;
    setTimeout(() => { if (current === comp) present(comp); }, 2000);
    return;
  }
  shownAt = new Date();
  setReady(true);
}

function answer(choice) {
  const comp = current;
  if (!comp || document.body.dataset.ready !== "1") return; // nothing on screen yet: ignore
  if (!viewed && choice !== "skip") return; // the buttons say why they are off
  setReady(false); // a second click cannot answer the same pair twice
  outbox.push({
    comparison_id: comp.id, choice, request_id: crypto.randomUUID().replaceAll("-", ""),
    shown_at: shownAt.toISOString(), response_ms: Date.now() - shownAt.getTime(),
  });
  flash(choice);
  answered.add(comp.id);
  history.push(comp);
  showProgress();
  showNext();
}

async function undo() {
  const local = history.length ? outbox.takeLast() : null;
  if (local) { // not sent yet: take it back here
    const comp = history.pop();
    answered.delete(comp.id);
    if (current) queue.unshift(current);
    showProgress();
    await present(comp);
    return;
  }
  setReady(false);
  try {
    await outbox.idle();
    const resp = await api.undo(batchId);
    showProgress(resp.progress);
    if (!resp.undone) { setMessage("Nothing to undo.", "info"); setReady(!!current); return; }
    history.pop();
    answered.delete(resp.undone.id);
    if (current && current.id !== resp.undone.id) queue.unshift(current);
    await present(withVideos(resp.undone));
  } catch (e) {
    setMessage(`Undo failed: ${e.message}`, "error");
    setReady(!!current);
  }
}

function flash(choice) {
  const el = $(`btn-${choice}`);
  el.classList.add("pressed");
  setTimeout(() => el.classList.remove("pressed"), 150);
}

// The batch's task statement, above the clips and in the help.
function showTask(statement) {
  if (!statement) return;
  for (const el of document.querySelectorAll(".task-statement")) el.textContent = statement;
  $("task").hidden = false;
}

function toggleHelp() { $("help").open = !$("help").open; }

function outboxStatus(box, err) {
  const n = box.size;
  $("sync").textContent = n ? `${n} answer${n > 1 ? "s" : ""} being saved…` : "all answers saved";
  $("sync").dataset.kind = n ? "busy" : "ok";
  document.body.dataset.unsent = String(n);
  if (err) setOffline(true);
  else showOffline();
}

async function main() {
  if (!token) {
    setMessage("Open this page with the link you were given (it contains your token).", "error");
    return;
  }
  if (!localStorage.getItem("paws.seenHelp")) $("help").open = true;
  $("help").addEventListener("toggle", () => localStorage.setItem("paws.seenHelp", "1"));
  try {
    await api.startSession();
    const batches = await api.batches();
    if (!batchId) {
      if (!batches.length) { setMessage("There is no labelling batch yet.", "info"); return; }
      batchId = batches[0].id;
    }
    const info = batches.find((b) => b.id === batchId);
    showTask(info?.task_statement);
    minViewing = info ? info.min_viewing !== false : true;
  } catch (e) {
    setMessage(e instanceof ApiError && e.status === 401
      ? "Your token was not accepted; ask for a new link." : `Cannot reach the server: ${e.message}`, "error");
    return;
  }
  $("batch-info").textContent = `batch ${batchId}`;
  outbox = new Outbox({
    api, storageKey: `paws.outbox.${batchId}.${token.slice(0, 8)}`,
    onSent: (resp) => {
      sentCount += 1;
      setOffline(false);
      showProgress(resp.progress);
      if (!current && retryTimer) { clearTimeout(retryTimer); retryTimer = null; refill(); }
    },
    onError: (e) => setMessage(`An answer was refused: ${e.message}`, "error"),
    onStatus: outboxStatus,
  });
  outbox.flush();
  for (const choice of ["left", "right", "equal", "skip"]) {
    $(`btn-${choice}`).addEventListener("click", () => answer(choice));
  }
  $("btn-play").addEventListener("click", () => player.toggle());
  $("btn-restart").addEventListener("click", () => player.restart());
  $("btn-back").addEventListener("click", () => player.step(-1));
  $("btn-fwd").addEventListener("click", () => player.step(1));
  $("btn-undo").addEventListener("click", () => undo());
  // After a choice in the menu the keys belong to the page again, not to the menu.
  $("speed").addEventListener("change", (e) => { setSpeed(Number(e.target.value)); e.target.blur(); });
  const saved = Number(localStorage.getItem(SPEED_KEY));
  if (SPEEDS.includes(saved)) setSpeed(saved);
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const f = KEYS[e.key];
    if (!f) return;
    // The page's keys win over a focused control (the speed menu would take the arrows);
    // a held key's auto-repeat answers nothing more.
    e.preventDefault();
    if (!e.repeat) f();
  });
  await refill();
}

main();
