// The labelling page: shows one pair, preloads the next, sends answers through the outbox.
import { ApiError, NetworkError, makeApi, tokenFromLink } from "./api.js";
import { Outbox } from "./outbox.js";
import { PairPlayer, makeVideo } from "./player.js";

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

const player = new PairPlayer({
  leftSlot: $("left-slot"), rightSlot: $("right-slot"),
  onTick: (f) => { $("frame").textContent = current ? `frame ${f + 1} / ${player.frames}` : ""; },
});

function setMessage(text, kind = "info") {
  const el = $("message");
  el.textContent = text || "";
  el.dataset.kind = kind;
  el.hidden = !text;
}

function setReady(ready) {
  document.body.dataset.ready = ready ? "1" : "0";
  for (const b of document.querySelectorAll(".answer")) b.disabled = !ready;
}

function setSpeed(rate) {
  $("speed").value = String(rate);
  player.setRate(rate);
}

function showProgress(p) {
  if (p) lastProgress = p;
  p = lastProgress;
  if (!p) return;
  const total = p.n_pairs * p.labels_per_pair;
  const pending = outbox ? outbox.size : 0;
  $("progress-bar").max = total;
  $("progress-bar").value = Math.min(total, p.done_pairs);
  $("progress-text").textContent =
    `batch: ${p.done_pairs} of ${p.n_pairs} pairs done · you: ${p.mine + pending} answered, ` +
    `${Math.max(0, p.open_for_me - pending)} left`;
}

function withVideos(comp) {
  comp.videos = comp.videos || [makeVideo(api.clipUrl(comp.left)), makeVideo(api.clipUrl(comp.right))];
  return comp;
}

let refillAgain = false;

async function refill() {
  if (refilling) { refillAgain = true; return; } // run once more when this one is done
  refilling = true;
  refillAgain = false;
  try {
    const resp = await api.next(batchId, 3);
    if (!outbox.size && !outbox.sending) showProgress(resp.progress);
    const known = new Set([current?.id, ...queue.map((c) => c.id)]);
    for (const c of resp.comparisons) {
      if (!known.has(c.id) && !answered.has(c.id)) queue.push(withVideos(c));
    }
    $("offline").hidden = true;
    if (!current && queue.length) await showNext();
    if (!current) {
      const text = {
        finished: "This batch is finished: there is nothing left for you to label. Thank you!",
        rendering: "Clips are still being rendered; pairs appear here as soon as they are ready…",
        waiting: "The remaining pairs are being labelled by other annotators; checking again shortly…",
        unavailable: "The remaining pairs have clips that failed to render; tell the study's admin.",
      }[resp.state] || "";
      setMessage(text, resp.state === "finished" ? "done" : "info");
      document.body.dataset.state = resp.state;
      if (resp.state !== "finished") setTimeout(refill, 2000);
    }
  } catch (e) {
    if (e instanceof NetworkError) {
      $("offline").hidden = false;
      setTimeout(refill, 3000);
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
  if (!comp) {
    current = null;
    setReady(false);
    player.leftSlot.replaceChildren();
    player.rightSlot.replaceChildren();
    refill();
    return;
  }
  await present(comp);
  refill(); // keep one pair preloaded behind this one
}

async function present(comp) {
  withVideos(comp);
  current = comp;
  setReady(false);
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

function toggleHelp() { $("help").open = !$("help").open; }

function outboxStatus(box, err) {
  const n = box.size;
  $("sync").textContent = n ? `${n} answer${n > 1 ? "s" : ""} being saved…` : "all answers saved";
  $("sync").dataset.kind = n ? "busy" : "ok";
  document.body.dataset.unsent = String(n);
  if (err) $("offline").hidden = false;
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
    if (!batchId) {
      const batches = await api.batches();
      if (!batches.length) { setMessage("There is no labelling batch yet.", "info"); return; }
      batchId = batches[0].id;
    }
  } catch (e) {
    setMessage(e instanceof ApiError && e.status === 401
      ? "Your token was not accepted; ask for a new link." : `Cannot reach the server: ${e.message}`, "error");
    return;
  }
  $("batch-info").textContent = `batch ${batchId}`;
  outbox = new Outbox({
    api, storageKey: `paws.outbox.${batchId}.${token.slice(0, 8)}`,
    onSent: (resp) => { $("offline").hidden = true; showProgress(resp.progress); },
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
  $("speed").addEventListener("change", (e) => setSpeed(Number(e.target.value)));
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || e.target.tagName === "SELECT") return;
    const f = KEYS[e.key];
    if (f) { e.preventDefault(); f(); }
  });
  await refill();
}

main();
