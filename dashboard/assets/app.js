// flapfarm dashboard: one page, hash routes, charts drawn as hand-written SVG.
// Every API call carries the bearer token the user entered (kept in sessionStorage);
// live streams are server-sent events read with fetch, so the token stays in a header.
"use strict";

const $ = (sel, root = document) => root.querySelector(sel);
const main = () => $("#main");
const SVG_NS = "http://www.w3.org/2000/svg";
let streams = [];       // AbortControllers of the current page's live streams
let timers = [];        // intervals of the current page

// ---------- plumbing ----------

function token() { return sessionStorage.getItem("flapfarm-token") || ""; }

function headers(extra = {}) {
  const h = { ...extra };
  if (token()) h["authorization"] = "Bearer " + token();
  return h;
}

async function api(path, opts = {}) {
  const r = await fetch(path, { ...opts, headers: headers(opts.headers || {}) });
  const text = await r.text();
  let body = null;
  try { body = text ? JSON.parse(text) : null; } catch (_) { body = text; }
  if (!r.ok) {
    const msg = body && body.error ? body.error : (r.status + " " + r.statusText);
    const e = new Error(msg); e.status = r.status; throw e;
  }
  return body;
}

async function apiText(path) {
  const r = await fetch(path, { headers: headers() });
  if (!r.ok) throw new Error(r.status + " " + r.statusText);
  return r.text();
}

// Follow a server-sent-event stream; `on(event, data)` per event. Reconnects after a
// drop until the page changes.
function live(path, on) {
  const ctl = new AbortController();
  streams.push(ctl);
  (async () => {
    while (!ctl.signal.aborted) {
      try {
        const r = await fetch(path, { headers: headers({ accept: "text/event-stream" }), signal: ctl.signal });
        if (!r.ok) {
          let msg = r.status + " " + r.statusText;
          try { msg = (await r.json()).error || msg; } catch (_) {}
          flash(msg);
          if (r.status === 401 || r.status === 403 || r.status === 404) return;
        } else {
          const reader = r.body.getReader();
          const dec = new TextDecoder();
          let buf = "";
          for (;;) {
            const { value, done } = await reader.read();
            if (done) break;
            buf += dec.decode(value, { stream: true });
            let cut;
            while ((cut = buf.indexOf("\n\n")) >= 0) {
              const block = buf.slice(0, cut); buf = buf.slice(cut + 2);
              let ev = "message", data = "";
              for (const line of block.split("\n")) {
                if (line.startsWith("event:")) ev = line.slice(6).trim();
                else if (line.startsWith("data:")) data += line.slice(5).trim();
              }
              if (!data) continue;
              let parsed; try { parsed = JSON.parse(data); } catch (_) { continue; }
              if (ev === "error") flash(parsed.error); else on(ev, parsed);
            }
          }
        }
      } catch (e) { if (ctl.signal.aborted) return; }
      await new Promise(res => setTimeout(res, 2000));
    }
  })();
  return ctl;
}

function every(ms, f) { timers.push(setInterval(f, ms)); }

function flash(msg, kind = "error") {
  const f = $("#flash");
  f.textContent = msg; f.className = kind; f.hidden = false;
  clearTimeout(flash.t);
  flash.t = setTimeout(() => { f.hidden = true; }, 8000);
}

function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

function fmt(v, digits = 4) {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  if (typeof v !== "number") return esc(v);
  if (v !== 0 && (Math.abs(v) < 1e-3 || Math.abs(v) >= 1e5)) return v.toExponential(digits - 1);
  return Number(v.toPrecision(digits)).toString();
}

function badge(s) { return `<span class="badge ${esc(s)}">${esc(s)}</span>`; }

function bar(frac) {
  const p = Math.max(0, Math.min(1, frac || 0)) * 100;
  return `<span class="bar"><span style="width:${p.toFixed(1)}%"></span></span>`;
}

function time(s) { return s ? esc(s.replace("T", " ").replace(/\.\d+Z$/, "Z")) : "–"; }

// ---------- SVG charts ----------

function el(name, attrs = {}, parent) {
  const e = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function extent(values, pad = 0.05) {
  const v = values.filter(x => Number.isFinite(x));
  if (!v.length) return [0, 1];
  let lo = Math.min(...v), hi = Math.max(...v);
  if (lo === hi) { lo -= 0.5 || 1; hi += 0.5 || 1; }
  const d = (hi - lo) * pad;
  return [lo - d, hi + d];
}

function ticks([lo, hi], n = 5) {
  const step = Math.pow(10, Math.floor(Math.log10((hi - lo) / n)));
  const err = (hi - lo) / n / step;
  const s = step * (err >= 7.5 ? 10 : err >= 3.5 ? 5 : err >= 1.5 ? 2 : 1);
  // Whole multiples of the step, so a tick at zero is 0, not a rounding residue.
  const out = [];
  for (let k = Math.ceil(lo / s); k * s <= hi + 1e-12; k++) out.push(Number((k * s).toPrecision(12)));
  return out;
}

// A plot frame: returns {svg, x(v), y(v)} with axes drawn and labelled.
function frame(host, xDom, yDom, xLabel, yLabel, w = 520, h = 320) {
  const m = { l: 62, r: 14, t: 10, b: 40 };
  const svg = el("svg", { width: w, height: h, viewBox: `0 0 ${w} ${h}` });
  host.appendChild(svg);
  const x = v => m.l + (v - xDom[0]) / (xDom[1] - xDom[0]) * (w - m.l - m.r);
  const y = v => h - m.b - (v - yDom[0]) / (yDom[1] - yDom[0]) * (h - m.t - m.b);
  const ax = el("g", { class: "axis" }, svg);
  el("line", { x1: m.l, x2: w - m.r, y1: h - m.b, y2: h - m.b }, ax);
  el("line", { x1: m.l, x2: m.l, y1: m.t, y2: h - m.b }, ax);
  for (const t of ticks(xDom)) {
    el("line", { x1: x(t), x2: x(t), y1: h - m.b, y2: h - m.b + 4 }, ax);
    el("text", { x: x(t), y: h - m.b + 16, "text-anchor": "middle" }, ax).textContent = fmt(t, 3);
  }
  for (const t of ticks(yDom)) {
    el("line", { x1: m.l - 4, x2: m.l, y1: y(t), y2: y(t) }, ax);
    el("text", { x: m.l - 6, y: y(t) + 4, "text-anchor": "end" }, ax).textContent = fmt(t, 3);
  }
  el("text", { x: (m.l + w - m.r) / 2, y: h - 6, "text-anchor": "middle" }, svg).textContent = xLabel;
  el("text", { x: 12, y: (m.t + h - m.b) / 2, "text-anchor": "middle", transform: `rotate(-90 12 ${(m.t + h - m.b) / 2})` }, svg).textContent = yLabel;
  return { svg, x, y };
}

function polyline(f, xs, ys, attrs) {
  const pts = xs.map((v, i) => [v, ys[i]]).filter(([a, b]) => Number.isFinite(a) && Number.isFinite(b));
  return el("polyline", { points: pts.map(([a, b]) => `${f.x(a).toFixed(1)},${f.y(b).toFixed(1)}`).join(" "), fill: "none", ...attrs }, f.svg);
}

// Viridis-like ramp for C_MS in [0, 1].
function cmsColour(c) {
  if (!Number.isFinite(c)) return "#bbb";
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const t = Math.max(0, Math.min(1, c)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(t)), f = t - i;
  const rgb = stops[i].map((v, k) => Math.round(v + (stops[i + 1][k] - v) * f));
  return `rgb(${rgb.join(",")})`;
}

// ---------- pages ----------

const pages = { campaigns: campaignsPage, campaign: campaignPage, transfers: transfersPage, workers: workersPage, bench: benchPage };

function route() {
  streams.forEach(s => s.abort()); streams = [];
  timers.forEach(clearInterval); timers = [];
  const parts = (location.hash || "#/campaigns").slice(2).split("/");
  const page = pages[parts[0]] ? parts[0] : "campaigns";
  document.querySelectorAll("nav a").forEach(a => a.classList.toggle("active", a.dataset.page === page || (page === "campaign" && a.dataset.page === "campaigns")));
  main().innerHTML = ""; main().className = "";
  pages[page](parts.slice(1)).catch(e => { main().innerHTML = `<p class="error">${esc(e.message)}</p>`; flash(e.message); });
}

// Campaigns: every campaign with its progress, live.
async function campaignsPage() {
  main().innerHTML = `<h1>Campaigns</h1><div class="panel"><table id="campaigns">
    <thead><tr><th>id</th><th>name</th><th>status</th><th>progress</th><th class="num">generations</th>
    <th class="num">evaluations</th><th class="num">hypervolume</th><th>simulator</th><th>created</th><th>finished</th></tr></thead>
    <tbody><tr><td colspan="10" class="muted">Loading…</td></tr></tbody></table></div>`;
  const draw = list => {
    const rows = list.campaigns.map(c => `<tr class="link" data-id="${c.id}" onclick="location.hash='#/campaign/${c.id}'">
      <td>${c.id}</td><td>${esc(c.name)}</td><td>${badge(c.status)}</td>
      <td>${bar(c.generations ? c.generations_done / c.generations : 0)}</td>
      <td class="num">${c.generations_done} / ${c.generations}</td>
      <td class="num">${c.evaluations.toLocaleString()}</td><td class="num">${fmt(c.hypervolume)}</td>
      <td><code>${esc(c.sim_version.slice(0, 24))}</code></td><td>${time(c.created_at)}</td><td>${time(c.finished_at)}</td></tr>`);
    $("#campaigns tbody").innerHTML = rows.join("") || `<tr><td colspan="10" class="muted">No campaign in the store yet: start one with <code>flapfarm run examples/paper.toml</code>.</td></tr>`;
  };
  draw(await api("/api/campaigns"));
  live("/api/live/campaigns", (ev, d) => draw(d));
}

// One campaign: live progress, hypervolume per generation, the front, design cards.
async function campaignPage([id]) {
  const st = { id, hv: [], front: null, campaign: null, axes: [0, 1], overlay: null, selected: null, genDone: -1 };
  main().innerHTML = `<h1 id="title">Campaign ${esc(id)}</h1>
    <div class="stats" id="stats"></div>
    <div class="grid">
      <div class="panel"><h2>Front <span class="legend">colour: C_MS (dark 0 → yellow 1); dashed: overlay</span></h2>
        <div class="controls" id="front-controls"></div><div id="front"></div></div>
      <div class="panel" id="card"><h2>Design</h2><p class="muted">Click a point of the front.</p></div>
      <div class="panel"><h2>Hypervolume per generation</h2><div id="hv"></div></div>
      <div class="panel"><h2>Genes of the front (parallel coordinates)</h2><div id="pcoords"></div></div>
      <div class="panel"><h2>Configuration</h2><pre id="config"></pre></div>
    </div>`;
  const c = await api(`/api/campaigns/${id}`);
  st.campaign = c;
  st.axes = [0, Math.min(1, c.objectives.length - 1)];
  $("#config").textContent = JSON.stringify(c.config, null, 2);
  drawStats(st);
  await refreshCurves(st);
  drawControls(st);
  live(`/api/live/campaigns/${id}`, async (ev, d) => {
    st.campaign = d.campaign;
    drawStats(st);
    if (d.campaign.generations_done !== st.genDone) await refreshCurves(st);
  });
}

function drawStats(st) {
  const c = st.campaign;
  $("#title").textContent = `Campaign ${c.id}: ${c.name}`;
  const run = c.running_generation !== null && c.running_generation !== undefined
    ? `${bar(c.running_population ? c.running_evaluated / c.running_population : 0)} ${c.running_evaluated} / ${c.running_population ?? "?"}`
    : "–";
  $("#stats").innerHTML = [
    ["status", badge(c.status)],
    ["generations done", `<span id="stat-generations">${c.generations_done}</span> / ${c.generations}`],
    ["evaluations", `<span id="stat-evaluations">${c.evaluations.toLocaleString()}</span>`],
    ["failed", c.failed],
    ["generation running", c.running_generation ?? "–"],
    ["its evaluations", run],
    ["hypervolume", `<span id="stat-hv">${fmt(c.hypervolume, 6)}</span>`],
    ["simulator", `<code>${esc(c.sim_version)}</code>`],
    ["created", time(c.created_at)], ["finished", time(c.finished_at)],
  ].map(([k, v]) => `<div class="stat"><b>${v}</b><span>${k}</span></div>`).join("");
}

// Fetch what is new: hypervolume rows after the last generation shown, and the front.
async function refreshCurves(st) {
  const last = st.hv.length ? st.hv[st.hv.length - 1].generation : null;
  const rows = await api(`/api/campaigns/${st.id}/hypervolume` + (last === null ? "" : `?after=${last}`));
  st.hv.push(...rows);
  st.genDone = st.campaign.generations_done;
  st.front = await api(`/api/campaigns/${st.id}/front`);
  drawHv(st); drawFront(st); drawParallel(st);
}

function drawControls(st) {
  const names = st.campaign.objectives;
  const opt = (sel) => names.map((n, i) => `<option value="${i}" ${i === sel ? "selected" : ""}>${esc(n)}</option>`).join("");
  $("#front-controls").innerHTML = `<label>x <select id="ax-x">${opt(st.axes[0])}</select></label>
    <label>y <select id="ax-y">${opt(st.axes[1])}</select></label>
    <label>overlay campaign <input id="overlay" size="4" placeholder="id"></label><button id="overlay-go">Overlay</button>`;
  $("#ax-x").onchange = e => { st.axes[0] = +e.target.value; drawFront(st); };
  $("#ax-y").onchange = e => { st.axes[1] = +e.target.value; drawFront(st); };
  $("#overlay-go").onclick = async () => {
    const other = $("#overlay").value.trim();
    if (!other) { st.overlay = null; drawFront(st); drawHv(st); return; }
    try {
      st.overlay = { id: other, front: await api(`/api/campaigns/${other}/front`), hv: await api(`/api/campaigns/${other}/hypervolume`) };
      drawFront(st); drawHv(st);
    } catch (e) { flash(e.message); }
  };
}

function drawHv(st) {
  const host = $("#hv"); host.innerHTML = "";
  const all = st.hv.concat(st.overlay ? st.overlay.hv : []);
  if (!all.length) { host.innerHTML = `<p class="muted">No generation completed yet.</p>`; return; }
  const f = frame(host, extent(all.map(r => r.generation), 0.02), extent(all.map(r => r.hypervolume)), "generation", "hypervolume");
  polyline(f, st.hv.map(r => r.generation), st.hv.map(r => r.hypervolume), { stroke: "#2463b4", "stroke-width": 2, id: "hv-line" });
  if (st.overlay) polyline(f, st.overlay.hv.map(r => r.generation), st.overlay.hv.map(r => r.hypervolume), { stroke: "#888", "stroke-dasharray": "4 3", "stroke-width": 1.5 });
  host.insertAdjacentHTML("beforeend", `<p class="legend">${st.hv.length} generations${st.overlay ? `; dashed: campaign ${esc(st.overlay.id)}` : ""}</p>`);
}

function drawFront(st) {
  const host = $("#front"); host.innerHTML = "";
  const members = (st.front && st.front.members || []).filter(m => m.objectives);
  if (!members.length) { host.innerHTML = `<p class="muted">No front yet.</p>`; return; }
  const [a, b] = st.axes;
  const names = st.campaign.objectives;
  const others = st.overlay ? st.overlay.front.members.filter(m => m.objectives) : [];
  const xs = members.concat(others).map(m => m.objectives[a]), ys = members.concat(others).map(m => m.objectives[b]);
  const f = frame(host, extent(xs), extent(ys), names[a] || `objective ${a}`, names[b] || `objective ${b}`);
  for (const m of others) el("circle", { class: "other", cx: f.x(m.objectives[a]), cy: f.y(m.objectives[b]), r: 4 }, f.svg);
  for (const m of members) {
    const key = `${m.generation}:${m.index}`;
    const c = el("circle", { class: "pt" + (st.selected === key ? " sel" : ""), cx: f.x(m.objectives[a]), cy: f.y(m.objectives[b]), r: 5.5, fill: cmsColour(m.c_ms), "data-key": key }, f.svg);
    el("title", {}, c).textContent = `(${key}) C_MS ${fmt(m.c_ms, 3)}; ${names.map((n, i) => `${n} ${fmt(m.objectives[i])}`).join("; ")}`;
    c.addEventListener("click", () => { st.selected = key; drawFront(st); openCard(st, m.generation, m.index); });
  }
  host.insertAdjacentHTML("beforeend", `<p class="legend">front after generation ${st.front.generation}: ${members.length} designs</p>`);
}

function drawParallel(st) {
  const host = $("#pcoords"); host.innerHTML = "";
  const members = st.front && st.front.members || [];
  const names = st.campaign.genes.length ? st.campaign.genes : (members[0] ? members[0].genes.map((_, i) => `x${i}`) : []);
  if (!members.length || !names.length) { host.innerHTML = `<p class="muted">No front yet.</p>`; return; }
  // Many genes: steeper, smaller labels with room below, so neighbours do not overprint.
  const steep = names.length > 12, angle = steep ? -80 : -45;
  const w = 520, h = steep ? 400 : 320, m = { l: 48, r: 20, t: 14, b: steep ? 150 : 90 };
  const svg = el("svg", { width: w, height: h, viewBox: `0 0 ${w} ${h}` }, host);
  const n = names.length;
  const X = i => m.l + (n === 1 ? 0 : i / (n - 1)) * (w - m.l - m.r);
  const doms = names.map((_, i) => extent(members.map(mm => mm.genes[i]), 0));
  const Y = (i, v) => { const [lo, hi] = doms[i]; return h - m.b - (hi === lo ? 0.5 : (v - lo) / (hi - lo)) * (h - m.t - m.b); };
  for (let i = 0; i < n; i++) {
    el("line", { x1: X(i), x2: X(i), y1: m.t, y2: h - m.b, stroke: "#9aa3ad" }, svg);
    el("text", { x: X(i), y: h - m.b + 10, "text-anchor": "end", style: steep ? "font-size: 9px" : "", transform: `rotate(${angle} ${X(i)} ${h - m.b + 10})` }, svg).textContent = names[i];
  }
  for (const mm of members) {
    el("polyline", { points: mm.genes.map((v, i) => `${X(i).toFixed(1)},${Y(i, v).toFixed(1)}`).join(" "), fill: "none", stroke: cmsColour(mm.c_ms), "stroke-opacity": 0.7 }, svg);
  }
}

async function openCard(st, g, i) {
  const card = $("#card");
  card.innerHTML = `<h2>Design (${g}, ${i})</h2><p class="muted">Loading…</p>`;
  const base = `/api/campaigns/${st.id}/designs/${g}/${i}`;
  const d = await api(base);
  const genes = d.genes.map((v, k) => `<tr><td>${esc(d.gene_names[k] || `x${k}`)}</td><td class="num">${fmt(v, 5)}</td></tr>`).join("");
  const objs = (d.objectives || []).map((v, k) => `<tr><td>${esc(d.objective_names[k] || `objective ${k}`)}</td><td class="num">${fmt(v, 5)}</td></tr>`).join("");
  card.innerHTML = `<h2 id="card-title">Design (${g}, ${i})</h2>
    <div class="stats">
      <div class="stat"><b>${d.blades ?? "–"}</b><span>B (blades)</span></div>
      <div class="stat"><b>${d.span_m ? fmt(d.span_m * 1000, 4) + " mm" : "–"}</b><span>S (span)</span></div>
      <div class="stat"><b id="card-cms">${fmt(d.c_ms, 3)}</b><span>C_MS</span></div>
      <div class="stat"><b>${badge(d.status || "not evaluated")}</b><span>evaluation</span></div>
    </div>
    ${d.error ? `<p class="error">${esc(d.error)}</p>` : ""}
    <div class="grid">
      <div><table><thead><tr><th>gene</th><th class="num">value</th></tr></thead><tbody>${genes}</tbody></table></div>
      <div><table><thead><tr><th>simulated</th><th class="num">value</th></tr></thead><tbody>${objs}
        <tr><td>mean lift, N</td><td class="num">${fmt(d.lift_mean_n, 5)}</td></tr>
        <tr><td>per-cycle sd of lift, N</td><td class="num">${fmt(d.lift_cycle_sd_n, 3)}</td></tr>
        <tr><td>mean drive power, W</td><td class="num">${fmt(d.power_mean_w, 5)}</td></tr>
        <tr><td>peak drive torque, N·m</td><td class="num">${fmt(d.peak_torque_nm, 5)}</td></tr>
        <tr><td>peak twist, rad</td><td class="num">${fmt(d.peak_twist_rad, 4)}</td></tr>
        <tr><td>simulation time, ms</td><td class="num">${fmt(d.wall_time_ms, 3)}</td></tr>
        <tr><td>worker</td><td class="num">${d.worker_id ?? "–"}</td></tr></tbody></table></div>
    </div>
    <h2>Planform (1:1 build template)</h2><div class="planform" id="planform">${d.wing ? "" : `<p class="muted">No wing (${esc(d.build_sheet_error || "test problem")}).</p>`}</div>
    <h2>Bench</h2><div id="bench-submit">${benchOffer(d)}</div>
    <h2>Lift and twist over the measured cycles</h2>
    <div id="series">${d.wing ? `<button id="series-go">Simulate now</button>` : `<p class="muted">No wing to simulate.</p>`}</div>
    <details><summary>Build sheet</summary><pre id="sheet">${esc(d.build_sheet_md || d.build_sheet_error || "")}</pre></details>`;
  if (d.wing) {
    apiText(`${base}/planform.svg`).then(svg => {
      const url = URL.createObjectURL(new Blob([svg], { type: "image/svg+xml" }));
      $("#planform").innerHTML = `<img alt="planform of design (${g}, ${i})" src="${url}">`;
    }).catch(e => { $("#planform").textContent = e.message; });
    $("#series-go").onclick = () => drawSeries(base);
  }
  const go = $("#bench-go");
  if (go) go.onclick = () => submitToBench(st.id, g, i);
}

// "Submit to bench": offered when the dashboard has a bench-agent and the design was
// simulated (its L_S is what the measurement is compared with). The server decides
// who may; a refusal is shown here with its reason.
function benchOffer(d) {
  if (!d.bench_agents.length) return `<p class="muted">This dashboard has no bench-agent: <code>flapfarm dashboard --agent URL</code> submits designs to a rig.</p>`;
  if (!d.wing || d.status !== "ok") return `<p class="muted">Only an evaluated wing can be built and measured.</p>`;
  const agents = d.bench_agents.length > 1
    ? `<label>agent <select id="bench-agent">${d.bench_agents.map((u, k) => `<option value="${k}">${esc(u)}</option>`).join("")}</select></label> `
    : `<span class="muted">${esc(d.bench_agents[0])}</span> `;
  return `<div class="controls">${agents}<button id="bench-go">Submit to bench</button></div><p id="bench-result" class="legend">Needs the operator role; submitting again returns the same job.</p>`;
}

async function submitToBench(campaign, g, i) {
  const agent = $("#bench-agent") ? +$("#bench-agent").value : 0;
  const out = $("#bench-result"), btn = $("#bench-go");
  btn.disabled = true;
  try {
    const r = await api(`/api/bench/${agent}/jobs`, {
      method: "POST", headers: { "content-type": "application/json" },
      body: JSON.stringify({ campaign: +campaign, generation: g, index: i }),
    });
    out.className = "info";
    out.innerHTML = `Job <b id="bench-job" data-job="${r.job.job_id}">${r.job.job_id}</b> ${badge(r.job.state)} on ${esc(r.url)}: <a href="#/bench">follow it on the Bench page</a>.`;
  } catch (e) {
    out.className = "error";
    out.textContent = e.status === 403 ? `Not submitted: ${e.message}` : e.message;
  } finally { btn.disabled = false; }
}

async function drawSeries(base) {
  const host = $("#series");
  host.innerHTML = `<p class="muted">Simulating…</p>`;
  const s = await api(`${base}/series`).catch(e => { host.innerHTML = `<p class="error">${esc(e.message)}</p>`; });
  if (!s) return;
  host.innerHTML = "";
  const f1 = frame(host, extent(s.t_s, 0), extent(s.lift_n), "time, s", "lift, N", 520, 220);
  polyline(f1, s.t_s, s.lift_n, { stroke: "#2463b4", "stroke-width": 1.2, id: "series-lift" });
  const f2 = frame(host, extent(s.t_s, 0), extent(s.twist_rad), "time, s", "tip twist, rad", 520, 220);
  polyline(f2, s.t_s, s.twist_rad, { stroke: "#b35c1e", "stroke-width": 1.2 });
  host.insertAdjacentHTML("beforeend", `<p class="legend">mean lift of this run ${fmt(s.mean_lift_n, 6)} N</p>`);
}

// Transfers: the table, Table II, STR against C_MS with the fit and its band.
async function transfersPage([cid]) {
  const list = await api("/api/campaigns?limit=200");
  const id = cid || (list.campaigns[0] && list.campaigns[0].id);
  const options = list.campaigns.map(c => `<option value="${c.id}" ${String(c.id) === String(id) ? "selected" : ""}>${c.id}: ${esc(c.name)}</option>`).join("");
  main().innerHTML = `<h1>Transfers</h1><div class="controls"><label>campaign <select id="tcampaign">${options}</select></label><span id="tnote" class="muted"></span></div>
    <div class="grid"><div class="panel"><h2>STR against C_MS</h2><div id="fig4"></div></div>
    <div class="panel"><h2>Table II</h2><div id="table2"></div></div></div>
    <div class="panel" style="margin-top:16px"><h2>Transfers</h2><div id="tlist"></div></div>`;
  $("#tcampaign").onchange = e => { location.hash = `#/transfers/${e.target.value}`; };
  if (!id) { $("#tnote").textContent = "No campaign in the store yet."; return; }
  let seen = null;
  const refresh = async () => drawTransfers(await api(`/api/transfers?campaign=${id}`));
  await refresh();
  live(`/api/live/campaigns/${id}`, async (ev, d) => {
    const key = JSON.stringify(d.transfers);
    if (seen !== null && key !== seen) await refresh();
    seen = key;
  });
}

function drawTransfers(t) {
  $("#tnote").textContent = t.gap_note || (t.formula ? `fit: ${t.formula}` : "");
  $("#tlist").innerHTML = `<table><thead><tr><th>id</th><th>label</th><th>origin</th><th>status</th><th>rig</th>
    <th class="num">C_MS</th><th class="num">L_S, N</th><th class="num">L_R, N</th><th class="num">STR</th><th>measured on</th></tr></thead><tbody>
    ${t.transfers.map(r => `<tr><td>${r.transfer_id}</td><td>${esc(r.label)}</td><td>${esc(r.origin)}</td><td>${badge(r.status)}</td><td>${esc(r.rig)}</td>
    <td class="num">${fmt(r.c_ms, 3)}</td><td class="num">${fmt(r.l_s_n, 4)}</td><td class="num">${fmt(r.l_r_n, 4)}${r.l_r_sd_n ? " ± " + fmt(r.l_r_sd_n, 2) : ""}</td>
    <td class="num">${fmt(r.str_gap, 3)}</td><td>${r.emulated === true ? badge("emulated") : r.emulated === false ? "rig" : "–"}</td></tr>`).join("")
    || `<tr><td colspan="10" class="muted">No transfer of this campaign yet.</td></tr>`}</tbody></table>`;
  $("#table2").innerHTML = t.table2.length ? `<table id="table2-rows"><thead><tr><th>label</th><th class="num">C_MS</th><th class="num">B</th><th class="num">S, mm</th>
    <th class="num">L_S, g</th><th class="num">L_R, g</th><th class="num">STR</th><th>measured on</th></tr></thead><tbody>
    ${t.table2.map(r => `<tr><td>${esc(r.label)}</td><td class="num">${fmt(r.c_ms, 3)}</td><td class="num">${r.blades}</td><td class="num">${fmt(r.span_mm, 4)}</td>
    <td class="num">${fmt(r.lift_sim_g, 3)}</td><td class="num">${fmt(r.lift_real_g, 3)}${r.lift_real_sd_g ? " ± " + fmt(r.lift_real_sd_g, 2) : ""}</td>
    <td class="num">${fmt(r.str_gap, 3)}</td><td>${esc(r.measured_on || "")}</td></tr>`).join("")}</tbody></table>` : `<p class="muted">No measured transfer yet.</p>`;
  const host = $("#fig4"); host.innerHTML = "";
  if (!t.table2.length) { host.innerHTML = `<p class="muted">Nothing measured yet.</p>`; return; }
  const band = t.gap && t.gap.bootstrap ? t.gap.bootstrap.band : null;
  const ys = t.table2.map(r => r.str_gap).concat(band ? band.lower.concat(band.upper) : []);
  const f = frame(host, [0, 1], extent(ys.concat([0]), 0.08), "C_MS", "STR");
  el("line", { x1: f.x(0), x2: f.x(1), y1: f.y(0), y2: f.y(0), stroke: "#bbb", "stroke-dasharray": "3 3" }, f.svg);
  if (band) {
    const pts = band.c_ms.map((c, k) => `${f.x(c)},${f.y(band.upper[k])}`).concat(band.c_ms.map((c, k) => `${f.x(c)},${f.y(band.lower[k])}`).reverse());
    el("polygon", { points: pts.join(" "), fill: "#2463b4", "fill-opacity": 0.15, stroke: "none", id: "fig4-band" }, f.svg);
  }
  if (t.gap) {
    const [lo, hi] = t.gap.c_ms_range;
    const xs = Array.from({ length: 81 }, (_, k) => lo + (hi - lo) * k / 80);
    const ev = x => t.gap.fit.coeffs.reduceRight((acc, c) => acc * x + c, 0);
    polyline(f, xs, xs.map(ev), { stroke: "#2463b4", "stroke-width": 2, id: "fig4-fit" });
  }
  for (const r of t.table2) {
    const c = el("circle", { cx: f.x(r.c_ms), cy: f.y(r.str_gap), r: 5, fill: r.origin === "hand" ? "#b35c1e" : "#2463b4", stroke: "#fff" }, f.svg);
    el("title", {}, c).textContent = `${r.label}: C_MS ${fmt(r.c_ms, 3)}, STR ${fmt(r.str_gap, 3)}`;
  }
  host.insertAdjacentHTML("beforeend", `<p class="legend">blue: evolved, orange: hand designs; line: fit${band ? "; band: 95 % bootstrap" : ""}${t.any_emulated ? "; measured on the emulated rig" : ""}</p>`);
}

// Workers: registered workers, what they stored in the running generations, the
// farm's evaluation rate from the live campaigns stream, and, when the coordinator
// serves the dashboard, who is connected and the leases each holds.
async function workersPage() {
  main().innerHTML = `<h1>Workers</h1><div class="stats"><div class="stat"><b id="rate">–</b><span>evaluations/s (all campaigns, live)</span></div>
    <div class="stat live-only"><b id="connected">–</b><span>connected</span></div><div class="stat live-only"><b id="leased">–</b><span>jobs leased</span></div>
    <div class="stat live-only"><b id="pending">–</b><span>jobs waiting</span></div></div>
    <p id="leases-note" class="legend" hidden></p>
    <div class="panel" id="workers-panel"><table id="workers"><thead><tr><th>id</th><th>name</th><th>host</th><th class="live-only">state</th><th class="num">threads</th><th>last heartbeat</th>
    <th class="num live-only">leases</th><th class="num live-only">oldest lease, s</th><th class="live-only">jobs held</th>
    <th class="num">evaluations, running generations</th><th class="num">evaluations/s</th><th class="num">failed</th><th class="num">mean sim time, ms</th><th>simulator</th></tr></thead><tbody></tbody></table>
    <p class="legend">Evaluations, their rate and failures count the generations now running. Jobs are CAMPAIGN/GENERATION/INDEX.</p></div>`;
  const draw = p => {
    const note = $("#leases-note");
    note.hidden = p.live; note.textContent = p.note || "";
    main().classList.toggle("store-only", !p.live);
    const connected = p.workers.filter(w => w.live && w.live.connected).length;
    $("#connected").textContent = p.live ? connected : "–";
    $("#leased").textContent = p.live ? p.leased : "–";
    $("#pending").textContent = p.live ? p.pending : "–";
    $("#workers tbody").innerHTML = p.workers.map(w => workerRow(w)).join("")
      || `<tr><td colspan="14" class="muted">No worker has registered.</td></tr>`;
  };
  draw(await api("/api/workers"));
  let last = null;
  live("/api/live/campaigns", async (ev, d) => {
    const total = d.campaigns.reduce((s, c) => s + c.evaluations, 0), now = performance.now();
    if (last) $("#rate").textContent = fmt((total - last.total) / ((now - last.now) / 1000), 3);
    last = { total, now };
    draw(await api("/api/workers"));
  });
}

function workerRow(w) {
  const l = w.live;
  const state = !l ? "–" : l.connected ? badge("connected") : `<span class="muted">gone</span>`;
  const jobs = !l || !l.jobs.length ? "" : `<details><summary>${esc(l.jobs[0].key)}${l.leases > 1 ? ", …" : ""}</summary>
    ${l.jobs.map(j => `<div><code>${esc(j.key)}</code> attempt ${j.attempt} ${j.holding === "lease" ? "" : badge(j.holding)} ${j.age_ms === null ? "" : fmt(j.age_ms / 1000, 3) + " s"}</div>`).join("")}
    ${l.leases > l.jobs.length ? `<div class="muted">and ${l.leases - l.jobs.length} more</div>` : ""}</details>`;
  return `<tr data-worker="${w.id}" data-leases="${l ? l.leases : ""}"><td>${w.id}</td><td>${esc(w.name)}</td><td>${esc(w.host)}</td><td class="live-only">${state}</td><td class="num">${w.threads}</td>
    <td>${time(w.last_heartbeat_at)}</td><td class="num live-only">${l ? l.leases : "–"}</td><td class="num live-only">${l && l.oldest_lease_ms !== null ? fmt(l.oldest_lease_ms / 1000, 3) : "–"}</td><td class="live-only">${jobs}</td>
    <td class="num">${w.running_evaluations}</td><td class="num">${fmt(w.evaluations_per_s, 3)}</td><td class="num">${w.running_failed}</td>
    <td class="num">${fmt(w.mean_wall_time_ms, 3)}</td><td><code>${esc(w.sim_version.slice(0, 24))}</code></td></tr>`;
}

// Bench: each agent's rig, its jobs by state with their history, and operator steps.
const STEPS = { awaiting_build: ["built"], awaiting_mount: ["mounted", "start"], running: ["abort"], failed: ["remeasure"], interrupted: ["remeasure"] };

async function benchPage() {
  main().innerHTML = `<h1>Bench</h1><div id="agents"><p class="muted">Loading…</p></div>`;
  const draw = async () => {
    const b = await api("/api/bench");
    if (!b.agents.length) { $("#agents").innerHTML = `<p class="muted">This dashboard has no bench-agent: start it with <code>--agent http://HOST:PORT</code>.</p>`; return; }
    $("#agents").innerHTML = b.agents.map(a => a.error ? `<div class="panel"><h2>${esc(a.url)}</h2><p class="error">${esc(a.error)}</p></div>` : agentPanel(a)).join("");
    document.querySelectorAll("button.step").forEach(btn => btn.onclick = () => step(btn));
  };
  await draw();
  every(2000, () => draw().catch(e => flash(e.message)));
}

function agentPanel(a) {
  const s = a.status;
  const byState = {};
  for (const j of a.jobs) (byState[j.state] = byState[j.state] || []).push(j);
  const groups = Object.entries(byState).map(([state, jobs]) => `<h2>${badge(state)} ${jobs.length}</h2>
    <table><thead><tr><th>job</th><th>label</th><th>design</th><th class="num">C_MS</th><th class="num">L_S, N</th><th class="num">L_R, N</th><th>steps</th><th>history</th></tr></thead><tbody>
    ${jobs.map(j => `<tr data-job="${j.job_id}" data-state="${esc(j.state)}"><td>${j.job_id}</td><td>${esc(j.label)}</td>
      <td>${j.campaign ? `<a href="#/campaign/${j.campaign.campaign_id}">${j.campaign.campaign_id}: (${j.campaign.generation}, ${j.campaign.index})</a>` : "hand"}</td>
      <td class="num">${fmt(j.c_ms, 3)}</td><td class="num">${fmt(j.sim_lift_n, 4)}</td><td class="num">${fmt(j.lift_mean_n, 4)}</td>
      <td>${(STEPS[j.state] || []).filter(x => !(x === "mounted" && j.mounted)).map(x => `<button class="step" data-agent="${a.index}" data-job="${j.job_id}" data-action="${x}">${x}</button>`).join("")}</td>
      <td>${j.events.length ? `<details><summary>${j.events.length} events</summary>${j.events.map(e => `<div>${new Date(e.at_unix_ms).toISOString().slice(11, 19)} ${esc(e.kind)} (${esc(e.actor)}) ${esc(e.detail)}</div>`).join("")}</details>` : ""}</td></tr>`).join("")}
    </tbody></table>`).join("");
  return `<div class="panel"><h2>${esc(s.agent_id)} — ${esc(s.rig)} ${s.emulated ? badge("emulated") : ""}</h2>
    <div class="stats"><div class="stat"><b>${s.running ? badge("running") : "idle"}</b><span>rig</span></div>
    <div class="stat"><b>${s.active_job_id ?? "–"}</b><span>active job</span></div><div class="stat"><b>${s.queued_jobs}</b><span>queued</span></div>
    <div class="stat"><b>${s.outbox_pending}</b><span>results to deliver</span></div><div class="stat"><b>${s.auto_operator ? "auto" : "manual"}</b><span>operator</span></div></div>
    ${s.last_delivery_error ? `<p class="error">${esc(s.last_delivery_error)}</p>` : ""}${groups || `<p class="muted">No jobs.</p>`}</div>`;
}

async function step(btn) {
  try {
    const j = await api(`/api/bench/${btn.dataset.agent}/jobs/${btn.dataset.job}/step`, {
      method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ action: btn.dataset.action }),
    });
    flash(`job ${j.job_id}: ${btn.dataset.action} → ${j.state}`, "info");
  } catch (e) { flash(e.message); }
}

// ---------- start ----------

$("#token-form").addEventListener("submit", e => {
  e.preventDefault();
  sessionStorage.setItem("flapfarm-token", $("#token").value.trim());
  $("#token").value = "";
  route();
});
window.addEventListener("hashchange", route);
route();
