// The dataset browser (/datasets/{id}): the behaviour levels as measured when the dataset was made,
// and its segments with level, episode, start, the labels each has received and its clip where one
// is rendered, filtered by level and by labelled or not; with a finished PAWS run chosen, each
// segment's weight in it. All requests go through api.js.
import { makeApi, tokenFromLink } from "./api.js";
import { cell, fillRows } from "./dom.js";

const PAGE = 50;
const api = makeApi({ token: tokenFromLink("paws.admin") || "" });
const datasetId = Number(location.pathname.split("/").filter(Boolean).pop());
let shown = [];

function pct(x) { return x === null || x === undefined ? "–" : `${(100 * x).toFixed(0)} %`; }

function filters() {
  const level = document.getElementById("level").value;
  const labelled = document.getElementById("labelled").value;
  const run = document.getElementById("run").value;
  return { ...(level === "" ? {} : { level: Number(level) }), ...(labelled === "" ? {} : { labelled }),
           ...(run === "" ? {} : { run_id: Number(run) }) };
}

function renderLevels(levels) {
  fillRows(document.querySelector("#levels tbody"), levels, (tr, lv) => {
    cell(tr, lv.level, "num");
    cell(tr, lv.behaviour ?? "–");
    cell(tr, lv.episodes, "num");
    cell(tr, lv.segments, "num");
    cell(tr, pct(lv.success_rate), "num");
    cell(tr, lv.mean_return === null ? "–" : lv.mean_return.toFixed(0), "num");
  });
  const select = document.getElementById("level");
  if (select.options.length === 1) {
    for (const lv of levels) {
      const o = document.createElement("option");
      o.value = String(lv.level);
      o.textContent = `level ${lv.level}`;
      select.appendChild(o);
    }
  }
}

async function clipCell(td, seg) {
  if (!seg.clip_url) {
    td.textContent = "not rendered";
    return;
  }
  const video = document.createElement("video");
  Object.assign(video, { controls: true, muted: true, loop: true, playsInline: true, preload: "auto", width: 128 });
  video.setAttribute("aria-label", `segment ${seg.segment}`);
  td.appendChild(video);
  video.src = await api.videoUrl({ url: seg.clip_url });
}

function renderSegments() {
  fillRows(document.querySelector("#segments tbody"), shown, (tr, seg) => {
    cell(tr, seg.segment, "num");
    cell(tr, seg.level, "num");
    cell(tr, seg.episode, "num");
    cell(tr, seg.start, "num");
    const l = seg.labels;
    cell(tr, `${l.won} / ${l.lost} / ${l.equal} / ${l.skip}`, "num");
    cell(tr, seg.weight === null ? "–" : seg.weight.toFixed(2), "num");
    clipCell(cell(tr, ""), seg).catch((e) => { document.getElementById("error").textContent = e.message; });
  });
}

async function load(more) {
  try {
    const page = await api.browseDataset(datasetId, { ...filters(), limit: PAGE, offset: more ? shown.length : 0 });
    document.getElementById("title").textContent = `dataset ${page.dataset_id} · ${page.task}, ` +
      `${page.segments_total} segments of ${page.segment_len} steps`;
    renderLevels(page.levels);
    shown = more ? shown.concat(page.segments) : page.segments;
    renderSegments();
    document.getElementById("matching").textContent = `${shown.length} of ${page.matching} matching segments shown`;
    document.getElementById("more").hidden = shown.length >= page.matching;
    document.getElementById("error").textContent = "";
    document.body.dataset.ready = "1";
  } catch (e) {
    document.getElementById("error").textContent = `could not load the dataset: ${e.message}`;
  }
}

// The finished PAWS runs on this dataset, whose segment weights the table can show.
async function fillRuns() {
  const runs = (await api.runs()).filter((r) => r.dataset_id === datasetId && r.status === "succeeded"
                                                && r.algo.startsWith("paws"));
  const select = document.getElementById("run");
  for (const r of runs) {
    const o = document.createElement("option");
    o.value = String(r.id);
    o.textContent = `run ${r.id}: ${r.algo}, seed ${r.seed}`;
    select.appendChild(o);
  }
}

for (const id of ["level", "labelled", "run"]) document.getElementById(id).addEventListener("change", () => load(false));
document.getElementById("more").addEventListener("click", () => load(true));
fillRuns().then(() => load(false), (e) => { document.getElementById("error").textContent = e.message; });
