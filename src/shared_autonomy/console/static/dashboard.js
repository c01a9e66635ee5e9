// The experimenter's dashboard: the full state of the console (condition, progress, live
// metrics, the SHFT bars) and its controls (pause, resume, replay or end the episode, start
// the next one). No build step; no dependencies. The server validates everything again.
"use strict";

(() => {
  const BY = { autonomy: "policy π0", shft: "SHFT posterior", next_best: "next best after an override" };

  const params = new URLSearchParams(location.search);
  const token = params.get("token") || sessionStorage.getItem("sa-experimenter-token") || "";
  if (params.get("token")) sessionStorage.setItem("sa-experimenter-token", token);

  const $ = (id) => document.getElementById(id);
  const api = { state: null, control: null, refusals: [], send: (m) => send(m) };
  window.saDashboard = api;

  let socket = null;
  let retry = 500;

  function connect() {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    socket = new WebSocket(`${scheme}//${location.host}/ws/experimenter?token=${encodeURIComponent(token)}`);
    document.body.dataset.connection = "connecting";
    socket.addEventListener("open", () => {
      retry = 500;
      document.body.dataset.connection = "open";
      showConnection("");
    });
    socket.addEventListener("message", (event) => receive(JSON.parse(event.data)));
    socket.addEventListener("close", (event) => {
      document.body.dataset.connection = "closed";
      if (event.code === 1008) {
        showConnection(`The console refused this dashboard: ${event.reason || "policy violation"}. Open the dashboard URL that \`shared-autonomy serve\` printed.`);
        render();
        return;
      }
      showConnection("Connection lost: reconnecting…");
      render();
      setTimeout(connect, retry);
      retry = Math.min(retry * 2, 5000);
    });
  }

  function send(message) {
    if (!socket || socket.readyState !== WebSocket.OPEN) return false;
    socket.send(JSON.stringify(message));
    return true;
  }

  function receive(message) {
    if (message.type === "state") {
      const previous = api.state; // within one boot: a restarted console counts from 0
      const stale = previous && previous.boot === message.state.boot;
      if (stale && message.state.version < previous.version) return;
      api.state = message.state;
      api.control = message.control;
      render();
    } else if (message.type === "refused") {
      api.refusals.push(message.reason);
      $("dash-refusal").textContent = `Refused: ${message.reason}`;
    } else if (message.type === "accepted") {
      $("dash-refusal").textContent = "";
    }
  }

  function showConnection(text) {
    $("connection").textContent = text;
    $("connection").hidden = !text;
  }

  const ACTIONS = { pause: "pause", resume: "resume", replay: "replay", end: "end_episode", proceed: "proceed" };
  for (const [id, type] of Object.entries(ACTIONS)) {
    $(id).addEventListener("click", () => send({ type }));
  }

  const bars = window.saBars;

  const rate = (count, shown) => (shown > 0 ? (count / shown).toFixed(3) : "—");

  function render() {
    const state = api.state;
    if (!state) return;
    const prompt = state.prompt;
    const live = document.body.dataset.connection === "open";
    document.body.dataset.phase = state.phase;
    document.body.dataset.paused = String(state.paused);
    $("participant").textContent = state.participant ? `Participant ${state.participant}` : "";
    const p = state.progress;
    const parts = [];
    if (p) parts.push(`Run ${p.index + 1} of ${p.total}: ${p.experiment}`);
    if (state.lh_step !== null && p) parts.push(`episode ${state.lh_step + 1} of ${p.episodes}`);
    if (state.lh_step !== null) parts.push(`LH step ${state.lh_step}${state.lh_step === 0 ? " (warm-up)" : ""}`);
    if (prompt) parts.push(`step ${prompt.step + 1}`);
    if (state.paused) parts.push("PAUSED");
    $("progress").textContent = parts.join(" · ") || "Waiting for the study to start…";
    const info = state.experiment_info;
    $("experiment").textContent = info ? (p && p.protocol ? `practice (with ${info.name}'s channels)` : info.name) : "—";
    $("description").textContent = info ? info.description : "—";
    $("direct-windows").textContent = info ? info.direct_windows : "—";
    $("phase").textContent = state.phase + (state.stopping ? ` (stopping: ${state.stopping})` : "");
    $("message").textContent = state.message;
    const c = api.control || { held: false, tabs: 0 };
    $("tabs").textContent = `${c.tabs} tab(s) open; ${c.held ? "one holds control" : "none holds control"}`;
    $("notice").textContent = state.notice || "";
    $("notice").hidden = !state.notice;

    const m = state.counters;
    $("m-steps").textContent = m.n_steps;
    $("m-ratings").textContent = `${m.n_positive} / ${m.n_negative}`;
    $("m-overrides").textContent = m.n_overrides;
    $("m-direct").textContent = m.n_direct;
    $("m-satisfaction").textContent = rate(m.n_positive, m.n_shown);
    $("m-override-rate").textContent = rate(m.n_overrides, m.n_shown);
    $("m-last").textContent = state.last_answer || "—";
    const w = state.world;
    $("m-world").textContent = `at ring ${w.cell[0]}, sector ${w.cell[1]}; carrying ${w.carried} of ${w.capacity}; ${w.remaining.length} object(s) left`;

    if (prompt && prompt.moment === "proposal") {
      $("proposal").textContent = `Proposes ${prompt.proposal_name} (${BY[prompt.proposed_by] || prompt.proposed_by})`;
    } else if (prompt) {
      $("proposal").textContent = prompt.moment === "after_override" ? "Waiting for the participant's direction after an override" : "Waiting for the participant's direction at a plan start";
    } else {
      $("proposal").textContent = "—";
    }
    const shft = prompt && prompt.shft && prompt.prior;
    bars($("prior-bars"), prompt ? (shft ? prompt.prior : prompt.probs) : null, shft ? null : prompt && prompt.proposal);
    $("prior-title").textContent = shft ? "Prior π0" : "Policy π0";
    $("posterior-group").hidden = !shft;
    if (shft) bars($("posterior-bars"), prompt.probs, prompt.proposal);
    $("goal").textContent = prompt && prompt.goal ? `Inferred goal: ring ${prompt.goal[0]}, sector ${prompt.goal[1]}` : "";

    const ended = ["done", "error", "closed"].includes(state.phase);
    $("pause").disabled = !live || state.paused || ended;
    $("resume").disabled = !live || !state.paused;
    const stoppable = live && state.in_episode && !state.stopping;
    $("replay").disabled = !stoppable;
    $("end").disabled = !stoppable;
    $("proceed").disabled = !live || state.phase !== "gate" || state.paused;
    const link = $("report-link");
    link.hidden = !state.report;
    if (state.report) link.setAttribute("href", state.report);
  }

  connect();
})();
