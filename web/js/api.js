// The only module that talks to the server (the only place that calls fetch).
// Errors come in two kinds: NetworkError (unreachable, 5xx: worth retrying) and ApiError (4xx: the
// request itself is wrong and retrying will not help). Every error body is the server's
// ErrorPublic: `detail`, one line to show, and `errors`, the invalid fields of a 422.

export class NetworkError extends Error {}

export class ApiError extends Error {
  constructor(status, detail, errors = []) {
    super(detail);
    this.status = status;
    this.errors = errors;
  }
}

// A token that came in the page's link is kept in this browser and taken out of the address bar,
// so that neither later loads of the page nor its history carry it.
export function tokenFromLink(storageKey) {
  const params = new URLSearchParams(location.search);
  const token = params.get("token");
  if (token) {
    localStorage.setItem(storageKey, token);
    params.delete("token");
    const query = params.toString();
    history.replaceState(null, "", location.pathname + (query ? `?${query}` : "") + location.hash);
  }
  return token || localStorage.getItem(storageKey);
}

export function makeApi({ token, base = "" }) {
  async function call(method, path, body) {
    const headers = { Authorization: `Bearer ${token}` };
    if (body !== undefined) headers["Content-Type"] = "application/json";
    let resp;
    try {
      resp = await fetch(base + path, {
        method, headers, cache: "no-store",
        body: body === undefined ? undefined : JSON.stringify(body),
      });
    } catch (e) {
      throw new NetworkError(`server unreachable (${e.message || e})`);
    }
    if (resp.status === 204) return null;
    if (resp.ok) return resp.json();
    let error = { detail: resp.statusText, errors: [] };
    try { error = { ...error, ...(await resp.json()) }; } catch { /* not JSON (a proxy's page) */ }
    // (503: the server answers but its label store does not; the page says so)
    if (resp.status >= 500) throw Object.assign(new NetworkError(`server error ${resp.status}: ${error.detail}`), { status: resp.status });
    throw new ApiError(resp.status, String(error.detail), error.errors);
  }

  // A file the admin token guards (a policy video), as an object URL a <video> can play.
  async function objectUrl(path) {
    let resp;
    try {
      resp = await fetch(base + path, { headers: { Authorization: `Bearer ${token}` }, cache: "no-store" });
    } catch (e) {
      throw new NetworkError(`server unreachable (${e.message || e})`);
    }
    if (!resp.ok) throw new ApiError(resp.status, `${path}: ${resp.status} ${resp.statusText}`);
    return URL.createObjectURL(await resp.blob());
  }

  return {
    batches: () => call("GET", "/api/label/batches"),
    next: (batchId, n) => call("GET", `/api/label/next?batch=${batchId}&n=${n}`),
    postLabel: (label) => call("POST", "/api/label", label),
    undo: (batchId) => call("POST", "/api/label/undo", { batch_id: batchId }),
    // <video> cannot send headers: clips are fetched with the session cookie this sets (HttpOnly,
    // SameSite=Strict), so no URL carries the token.
    startSession: () => call("POST", "/api/session"),
    clipUrl: (clip) => `${base}${clip.url}`,
    // training runs (dashboard)
    runs: () => call("GET", "/api/runs"),
    run: (runId) => call("GET", `/api/runs/${runId}`),
    runMetrics: (runId, afterId) => call("GET", `/api/runs/${runId}/metrics?after_id=${afterId}`),
    cancelRun: (runId) => call("POST", `/api/runs/${runId}/cancel`),
    train: (body) => call("POST", "/api/train", body),
    labelCounts: () => call("GET", "/api/label-counts"),
    batchStats: (batchId) => call("GET", `/api/batches/${batchId}/stats`),
    // method comparisons (compare page)
    comparisons: () => call("GET", "/api/comparisons"),
    comparison: (id) => call("GET", `/api/comparisons/${id}`),
    createComparison: (body) => call("POST", "/api/comparisons", body),
    cancelComparison: (id) => call("POST", `/api/comparisons/${id}/cancel`),
    runVideos: (runId) => call("GET", `/api/runs/${runId}/videos`),
    videoUrl: (video) => objectUrl(video.url),
    browseDataset: (datasetId, query) =>
      call("GET", `/api/datasets/${datasetId}/browse?${new URLSearchParams(query)}`),
  };
}
