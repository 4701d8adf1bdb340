// The training dashboard: runs and their status, live success-rate and return curves of the ticked
// runs overlaid (plotly.js), the smoothed maximum and last value, label counts per batch/annotator.
// The admin token comes from the link (?token=...), is kept in this browser and taken out of the
// address bar. All requests go through api.js.
import { ApiError, makeApi, tokenFromLink } from "./api.js";
import { cell } from "./dom.js";
import { smoothedMax } from "./smooth.js";

const POLL_MS = 3000;
const params = new URLSearchParams(location.search);
const api = makeApi({ token: tokenFromLink("paws.admin") || "" });

const curves = new Map(); // run id -> {lastId, metrics: {key: [[step, value], ...]}}
const selected = new Set((params.get("runs") || "").split(",").filter(Boolean).map(Number));
let runs = [];

function fmt(x, pct) {
  if (x === null || x === undefined || Number.isNaN(x)) return "–";
  return pct ? `${(100 * x).toFixed(0)} %` : x.toFixed(0);
}

function points(runId, key) {
  return (curves.get(runId)?.metrics[key] || []).slice().sort((a, b) => a[0] - b[0]);
}

function renderRuns() {
  const body = document.querySelector("#runs tbody");
  body.replaceChildren();
  for (const r of runs) {
    const tr = document.createElement("tr");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.setAttribute("aria-label", `show run ${r.id} (${r.algo}, seed ${r.seed}) in the charts`);
    box.checked = selected.has(r.id);
    box.addEventListener("change", () => {
      box.checked ? selected.add(r.id) : selected.delete(r.id);
      refresh();
    });
    tr.appendChild(document.createElement("td")).appendChild(box);
    cell(tr, r.id);
    cell(tr, r.task);
    cell(tr, r.algo);
    cell(tr, r.seed, "num");
    cell(tr, r.status + (r.error ? `: ${r.error}` : ""), `status-${r.status}`);
    cell(tr, `${r.step}/${r.total_steps ?? "?"}`, "num");
    const sr = points(r.id, "eval/success_rate").map((p) => p[1]);
    const ret = points(r.id, "eval/return").map((p) => p[1]);
    cell(tr, fmt(r.summary?.["eval/success_rate/max_smoothed"] ?? smoothedMax(sr), true), "num");
    cell(tr, fmt(sr.length ? sr[sr.length - 1] : null, true), "num");
    cell(tr, fmt(ret.length ? ret[ret.length - 1] : null, false), "num");
    const actions = cell(tr, "");
    if (r.status === "queued" || r.status === "running") {
      const b = document.createElement("button");
      b.textContent = "cancel";
      b.addEventListener("click", async () => {
        if (!confirm(`Cancel run ${r.id} (${r.algo}, seed ${r.seed})? A cancelled run cannot be resumed.`)) return;
        try {
          await api.cancelRun(r.id);
        } catch (e) {
          document.getElementById("error").textContent = `could not cancel run ${r.id}: ${e.message}`;
          return;
        }
        refresh();
      });
      actions.appendChild(b);
    }
    body.appendChild(tr);
  }
}

function renderCharts() {
  for (const [key, div, title, pct] of [
    ["eval/success_rate", "chart-success", "success rate", true],
    ["eval/return", "chart-return", "return", false],
  ]) {
    const traces = runs.filter((r) => selected.has(r.id)).map((r) => {
      const pts = points(r.id, key);
      return { x: pts.map((p) => p[0]), y: pts.map((p) => p[1]), mode: "lines+markers",
               name: `${r.id} ${r.algo} s${r.seed}` };
    });
    // No point to draw: say so instead of empty axes.
    const none = !traces.some((t) => t.x.length);
    const why = !runs.length ? "no training runs yet" : !traces.length ? "tick a run to see its curve"
      : "no evaluation points yet for the ticked runs";
    Plotly.react(div, traces, {
      title: { text: title }, margin: { t: 40, r: 10, l: 50, b: 90 },
      xaxis: { title: { text: "policy step" }, visible: !none },
      yaxis: { ...(pct ? { range: [0, 1], tickformat: ".0%" } : {}), visible: !none },
      annotations: none ? [{ text: why, showarrow: false, xref: "paper", yref: "paper", x: 0.5, y: 0.5 }] : [],
      legend: { orientation: "h", y: -0.3 },  // below the axis title, not on it
    }, { responsive: true, displaylogo: false });
  }
}

// One row per batch and labeller; a batch's first row links to comparing methods on its labels.
function renderLabels(counts) {
  const body = document.querySelector("#labels tbody");
  body.replaceChildren();
  const linked = new Set();
  for (const c of counts) {
    const tr = document.createElement("tr");
    cell(tr, c.dataset_id, "num");
    cell(tr, `${c.batch_id} ${c.batch}`);
    cell(tr, c.labeller);
    cell(tr, c.kind);
    cell(tr, c.labels, "num");
    cell(tr, c.skips, "num");
    const compare = cell(tr, "");
    if (!linked.has(c.batch_id)) {
      linked.add(c.batch_id);
      const a = document.createElement("a");
      a.href = `/compare?batch=${c.batch_id}`;
      a.textContent = "compare methods";
      a.setAttribute("aria-label", `compare methods on batch ${c.batch_id}'s labels`);
      compare.appendChild(a);
    }
    body.appendChild(tr);
  }
}

const QUALITY_EVERY = 10; // polls between refreshes of the labeller-quality view (its stats cost more)
let polls = 0;

function pct(x) { return x === null || x === undefined ? "–" : `${(100 * x).toFixed(0)} %`; }
function secs(ms) { return ms === null || ms === undefined ? "–" : (ms / 1000).toFixed(1); }

// One row per batch and labeller; the plot shows each labeller's gold accuracy with its interval.
function renderQuality(stats) {
  const body = document.querySelector("#quality tbody");
  body.replaceChildren();
  const gold = { x: [], y: [], lo: [], hi: [] };
  for (const st of stats) {
    for (const q of st.quality) {
      const tr = document.createElement("tr");
      cell(tr, st.batch_id, "num");
      cell(tr, q.name);
      // gold accuracy next to the name: on a phone's width it needs no sideways scrolling
      cell(tr, q.gold_accuracy === null ? "no gold answered"
        : `${pct(q.gold_accuracy)} (${pct(q.gold_ci[0])}–${pct(q.gold_ci[1])}), ${q.gold_correct}/${q.gold_answered}`, "num");
      cell(tr, q.labels, "num"); // skips apart, as in the labels table above
      cell(tr, q.kind);
      cell(tr, q.kappa === null ? "–" : `${q.kappa.toFixed(2)} (${q.kappa_pairs})`, "num");
      const t = q.response_ms;
      cell(tr, `${secs(t.p10)} / ${secs(t.p50)} / ${secs(t.p90)}`, "num");
      cell(tr, `${q.skips} (${pct(q.skip_share)})`, "num");
      cell(tr, pct(q.equal_share), "num");
      body.appendChild(tr);
      if (q.gold_accuracy !== null) {
        gold.x.push(`${q.name} (batch ${st.batch_id})`);
        gold.y.push(q.gold_accuracy);
        gold.lo.push(q.gold_accuracy - q.gold_ci[0]);
        gold.hi.push(q.gold_ci[1] - q.gold_accuracy);
      }
    }
  }
  // Without a gold pair answered there is nothing to plot: no empty chart.
  document.getElementById("chart-quality").hidden = !gold.x.length;
  if (gold.x.length) Plotly.react("chart-quality", [{
    type: "scatter", mode: "markers", x: gold.x, y: gold.y, name: "gold accuracy",
    error_y: { type: "data", symmetric: false, array: gold.hi, arrayminus: gold.lo },
  }], {
    title: { text: "gold accuracy per labeller<br>(95 % Wilson interval)" }, // two lines: a phone's width
    margin: { t: 60, r: 10, l: 50, b: 90 }, yaxis: { range: [0, 1.05], tickformat: ".0%" },
  }, { responsive: true, displaylogo: false });
  document.body.dataset.quality = String(body.children.length);
}

async function refreshQuality(counts) {
  const ids = [...new Set(counts.map((c) => c.batch_id))].sort((a, b) => b - a).slice(0, 10);
  renderQuality(await Promise.all(ids.map((id) => api.batchStats(id))));
}

async function pull(runId) {
  const c = curves.get(runId) || { lastId: 0, metrics: {} };
  const fresh = await api.runMetrics(runId, c.lastId);
  for (const [key, pts] of Object.entries(fresh.metrics)) {
    c.metrics[key] = (c.metrics[key] || []).concat(pts);
  }
  c.lastId = fresh.last_metric_id;
  curves.set(runId, c);
}

// The first view ticks the newest run that has evaluation points (a queued, cancelled or just
// started run newer than it would leave both charts empty).
function tickDefault() {
  if (ticked || !runs.length) return;
  ticked = true;
  if (selected.size) return; // the link named its runs
  const drawn = runs.find((r) => points(r.id, "eval/success_rate").length || points(r.id, "eval/return").length);
  if (drawn) selected.add(drawn.id);
}

let ticked = false;
let busy = false; // a poll is out: the next waits for it rather than overlapping it
let again = false;
let timer = null;

async function refresh() {
  if (busy) { again = true; return; }
  busy = true;
  again = false;
  try {
    runs = await api.runs();
    // Finished runs are pulled once; running ones every poll, only their new points.
    await Promise.all(runs.filter((r) => selected.has(r.id) || r.status === "running"
                                         || !curves.has(r.id)).map((r) => pull(r.id)));
    tickDefault();
    renderRuns();
    renderCharts();
    const counts = await api.labelCounts();
    renderLabels(counts);
    if (polls++ % QUALITY_EVERY === 0) await refreshQuality(counts);
    document.getElementById("error").textContent = "";
    document.body.dataset.ready = "1";
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) { // polling on would only be refused again
      clearInterval(timer);
      document.getElementById("error").textContent = "The dashboard needs the server's admin token: open it " +
        "once as /dashboard?token=ADMIN_TOKEN (PAWS_ADMIN_TOKEN, or the token `paws demo` printed); " +
        "this browser keeps it.";
    } else {
      document.getElementById("error").textContent = `could not load runs: ${e.message}`;
    }
  } finally {
    busy = false;
    if (again) refresh();
  }
}

refresh();
timer = setInterval(refresh, POLL_MS);
