// Method comparisons: start one on a batch's labels (every chosen algorithm over the same seeds),
// follow its runs (done / queued / failed), read its table (success and return as mean ± 2 SE over
// seeds, PAWS's lead paired by seed), a bar chart with error bars and the runs' success curves
// overlaid, and two runs' policy videos side by side. `?id=N` shows comparison N; `?batch=N` (the
// dashboard's link) marks batch N's row and puts it in view. The admin token comes from the link
// (?token=...) or this browser, as on the dashboard. All requests go through api.js.
import { makeApi, tokenFromLink } from "./api.js";
import { cell, fillRows } from "./dom.js";

const POLL_MS = 3000;
const api = makeApi({ token: tokenFromLink("paws.admin") || "" });
const params = new URLSearchParams(location.search);
const shown = Number(params.get("id")) || null;
const chosenBatch = Number(params.get("batch")) || null;
let chosenShown = false; // the chosen batch's row is put in view once, not on every poll
const curves = new Map(); // run id -> {lastId, points: [[step, value], ...], ended}
const COLOURS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#4e342e", "#ad1457"];

function pm(mean, se, scale) {
  if (mean === null || mean === undefined) return "–";
  return `${(scale * mean).toFixed(1)}` + (se === null || se === undefined ? "" : ` ± ${(scale * se).toFixed(1)}`);
}

function num(x, scale) { return x === null || x === undefined ? "–" : (scale * x).toFixed(1); }

function labelsText(labels) {
  const parts = Object.entries(labels).map(([k, v]) => `${k} ${Array.isArray(v) ? v.join(",") : v}`);
  return parts.length ? parts.join(", ") : "all labels";
}

function showError(e, what) {
  document.getElementById("error").textContent = e ? `${what}: ${e.message}` : "";
}

function parseJson(id) {
  const text = document.getElementById(id).value.trim() || "{}";
  try {
    return JSON.parse(text);
  } catch (e) {
    throw new Error(`${id}: not JSON (${e.message})`);
  }
}

// The request: the batch's labels, and only the settings the user gave (the server's defaults else).
function request(datasetId, batchId) {
  const body = { dataset_id: datasetId, labels: { batch_id: batchId } };
  const algos = document.getElementById("algos").value.split(",").map((a) => a.trim()).filter(Boolean);
  if (algos.length) body.algos = algos;
  const seeds = Number(document.getElementById("seeds").value || 5);
  body.seeds = [...Array(seeds).keys()];
  const options = parseJson("options");
  const steps = document.getElementById("steps").value;
  if (steps) options.steps = Number(steps);
  body.options = options;
  body.algo_options = parseJson("algo-options");
  return body;
}

async function start(datasetId, batchId) {
  try {
    const made = await api.createComparison(request(datasetId, batchId));
    location.search = `?id=${made.id}`;
  } catch (e) {
    showError(e, "could not start the comparison");
  }
}

function renderBatches(counts) {
  const byBatch = new Map();
  for (const c of counts) {
    const b = byBatch.get(c.batch_id) || { ...c, labels: 0 };
    b.labels += c.labels;
    byBatch.set(c.batch_id, b);
  }
  fillRows(document.querySelector("#batches tbody"), [...byBatch.values()], (tr, b) => {
    const data = document.createElement("a");
    data.href = `/datasets/${b.dataset_id}`;
    data.textContent = `dataset ${b.dataset_id}`;
    cell(tr, "").appendChild(data);
    cell(tr, `${b.batch_id} ${b.batch}`);
    cell(tr, b.labels, "num");
    const button = document.createElement("button");
    button.type = "button";
    button.textContent = "compare methods on these labels";
    button.dataset.batch = String(b.batch_id);
    button.addEventListener("click", () => start(b.dataset_id, b.batch_id));
    cell(tr, "").appendChild(button);
    if (b.batch_id === chosenBatch) tr.classList.add("chosen");
  });
  const chosen = document.querySelector("#batches tr.chosen button");
  if (chosen && !chosenShown) {
    chosenShown = true;
    chosen.scrollIntoView({ block: "center" });
    chosen.focus();
  }
}

function renderList(list) {
  fillRows(document.querySelector("#comparisons tbody"), list, (tr, c) => {
    const link = document.createElement("a");
    link.href = `/compare?id=${c.id}`;
    link.textContent = `comparison ${c.id}`;
    cell(tr, "").appendChild(link);
    cell(tr, c.dataset_id, "num");
    cell(tr, labelsText(c.labels));
    cell(tr, c.algos.join(", "));
    cell(tr, c.status, `status-${c.status}`);
    cell(tr, `${c.runs.done} / ${c.runs.queued + c.runs.running} / ${c.runs.failed}`, "num");
  });
}

function renderDetail(c) {
  document.getElementById("detail").hidden = false;
  document.getElementById("detail-title").textContent = `Comparison ${c.id}: ${c.status}`;
  document.getElementById("detail-what").textContent =
    `${c.task}, dataset ${c.dataset_id}, ${labelsText(c.labels)}; ${c.algos.join(", ")} over seeds ` +
    `${c.seeds.join(", ")} (preset ${c.preset}).`;
  const total = c.run_list.length;
  const ended = c.runs.done + c.runs.failed + c.runs.cancelled;
  const bar = document.getElementById("progress");
  bar.max = total;
  bar.value = ended;
  document.getElementById("progress-text").textContent =
    `runs: ${c.runs.done} done, ${c.runs.running} running, ${c.runs.queued} queued, ${c.runs.failed} failed` +
    (c.runs.cancelled ? `, ${c.runs.cancelled} cancelled` : "") + ` (of ${total})`;
  document.getElementById("cancel").hidden = c.status === "done" || c.status === "cancelled";

  fillRows(document.querySelector("#table tbody"), c.table, (tr, row) => {
    cell(tr, row.algo);
    cell(tr, row.seeds, "num");
    cell(tr, pm(row.success_mean, row.success_2se, 100), "num");
    cell(tr, pm(row.return_mean, row.return_2se, 1), "num");
  });
  fillRows(document.querySelector("#leads tbody"), c.leads, (tr, row) => {
    cell(tr, row.algo);
    cell(tr, row.seeds, "num");
    cell(tr, pm(row.success_lead_mean, row.success_lead_2se, 100), "num");
    cell(tr, pm(row.return_lead_mean, row.return_lead_2se, 1), "num");
    cell(tr, `${row.ahead} of ${row.seeds}`, "num");
  });
  fillRows(document.querySelector("#run-list tbody"), c.run_list, (tr, r) => {
    const link = document.createElement("a");
    link.href = `/dashboard?runs=${r.id}`;
    link.textContent = `run ${r.id}`;
    cell(tr, "").appendChild(link);
    cell(tr, r.algo);
    cell(tr, r.seed, "num");
    cell(tr, r.status + (r.error ? `: ${r.error}` : ""));
    cell(tr, `${r.step}/${r.total_steps ?? "?"}`, "num");
    cell(tr, num(r.success, 100), "num");
    cell(tr, num(r.return, 1), "num");
  });

  const rows = c.table.filter((row) => row.success_mean !== null);
  Plotly.react("chart-bars", [{
    type: "bar", x: rows.map((row) => row.algo), y: rows.map((row) => 100 * row.success_mean),
    error_y: { type: "data", array: rows.map((row) => 100 * (row.success_2se ?? 0)), visible: true },
    text: rows.map((row) => `${row.seeds} seeds`), hoverinfo: "x+y+text", name: "success",
  }], {
    title: { text: "success % (max smoothed), mean ± 2 SE over seeds" },
    margin: { t: 40, r: 10, l: 50, b: 60 }, yaxis: { range: [0, 105] },
  }, { responsive: true, displaylogo: false });
  document.body.dataset.bars = String(rows.length);
}

async function renderCurves(c) {
  // Finished runs are pulled once; running ones every poll, only their new points.
  await Promise.all(c.run_list.filter((r) => r.status !== "queued" && !curves.get(r.id)?.ended).map(async (r) => {
    const old = curves.get(r.id) || { lastId: 0, points: [] };
    const fresh = await api.runMetrics(r.id, old.lastId);
    curves.set(r.id, { lastId: fresh.last_metric_id, ended: !["queued", "running"].includes(r.status),
                       points: old.points.concat(fresh.metrics["eval/success_rate"] || []) });
  }));
  const seen = new Set();
  const traces = c.run_list.filter((r) => curves.has(r.id)).map((r) => {
    const pts = curves.get(r.id).points.slice().sort((a, b) => a[0] - b[0]);
    const first = !seen.has(r.algo);
    seen.add(r.algo);
    return { x: pts.map((p) => p[0]), y: pts.map((p) => p[1]), mode: "lines", name: r.algo,
             legendgroup: r.algo, showlegend: first, hovertext: `run ${r.id}, seed ${r.seed}`,
             line: { color: COLOURS[c.algos.indexOf(r.algo) % COLOURS.length] } };
  });
  Plotly.react("chart-curves", traces, {
    title: { text: "success rate of every run" }, margin: { t: 40, r: 10, l: 50, b: 90 },
    xaxis: { title: { text: "policy step" } }, yaxis: { range: [0, 1], tickformat: ".0%" },
    legend: { orientation: "h", y: -0.3 },
  }, { responsive: true, displaylogo: false });
  document.body.dataset.curves = String(traces.length);
}

// Policy videos: two runs side by side, each with its filmed evaluation episodes.
const videos = new Map(); // run id -> its listed videos, once there are some
const sides = { a: null, b: null }; // run id each side shows

const chosen = { a: false, b: false }; // whether the user picked the side's run

function fillSelect(side, runs, fallback) {
  const select = document.getElementById(`video-${side}`);
  const want = chosen[side] ? Number(select.value) : fallback;
  select.replaceChildren(...runs.map((r) => {
    const o = document.createElement("option");
    o.value = String(r.id);
    o.textContent = `${r.id}: ${r.algo}, seed ${r.seed}`;
    return o;
  }));
  if (runs.some((r) => r.id === want)) select.value = String(want);
}

async function showVideos(side) {
  const runId = Number(document.getElementById(`video-${side}`).value) || null;
  if (!runId) return true;
  if (!videos.has(runId)) {
    const listed = await api.runVideos(runId);
    if (!listed.length) return false; // not filmed yet: asked again at the next poll
    videos.set(runId, listed);
  }
  if (sides[side] === runId) return true;
  sides[side] = runId;
  const box = document.getElementById(`videos-${side}`);
  box.replaceChildren();
  for (const v of videos.get(runId)) {
    const figure = document.createElement("figure");
    const video = document.createElement("video");
    Object.assign(video, { controls: true, muted: true, loop: true, playsInline: true, preload: "auto", width: 192 });
    video.setAttribute("aria-label", `run ${runId}, episode ${v.episode}`);
    video.src = await api.videoUrl(v);
    const caption = document.createElement("figcaption");
    const mark = document.createElement("span");
    mark.className = v.success ? "ok" : "miss";
    mark.textContent = v.success ? "success" : "no success";
    caption.append(`episode ${v.episode}: `, mark, `, return ${v.return.toFixed(1)}`);
    figure.append(video, caption);
    box.appendChild(figure);
  }
  document.body.dataset.videos = String(document.querySelectorAll(".videos video").length);
  return true;
}

// Both sides filled, once the runs have succeeded: the first run of the first two algorithms.
async function renderVideos(c) {
  const done = c.run_list.filter((r) => r.status === "succeeded");
  const first = (algo) => done.find((r) => r.algo === algo)?.id;
  fillSelect("a", done, first(c.algos[0]));
  fillSelect("b", done, first(c.algos[1] ?? c.algos[0]));
  const shownA = await showVideos("a");
  const shownB = await showVideos("b");
  return shownA && shownB;
}

for (const side of ["a", "b"]) {
  document.getElementById(`video-${side}`).addEventListener("change", () => {
    chosen[side] = true;
    showVideos(side).catch((e) => showError(e, "could not load the videos"));
  });
}

let timer = null;

async function refresh() {
  try {
    if (shown) {
      const c = await api.comparison(shown);
      renderDetail(c);
      await renderCurves(c);
      const filmed = c.videos === 0 || await renderVideos(c);
      document.body.dataset.status = c.status;
      // Videos are filmed after their runs: the page keeps asking until both sides have theirs.
      if ((c.status === "done" && filmed) || c.status === "cancelled") clearInterval(timer);
    }
    renderBatches(await api.labelCounts());
    renderList(await api.comparisons());
    showError(null);
    document.body.dataset.ready = "1";
  } catch (e) {
    showError(e, "could not load the comparisons");
  }
}

document.getElementById("cancel").addEventListener("click", async () => {
  try {
    await api.cancelComparison(shown);
  } catch (e) {
    showError(e, "could not cancel");
  }
  refresh();
});

refresh();
timer = setInterval(refresh, POLL_MS);
