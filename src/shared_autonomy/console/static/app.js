// The operator console's page: draws the state the server pushes, sends the participant's
// answers. No build step; no dependencies. The server validates everything again.
"use strict";

(() => {
  const DIRECTIONS = ["Left", "Right", "Forward", "Back"]; // action codes 0..3
  const ORDER = ["Override", "Good", "Bad", ...DIRECTIONS, "Continue"];
  const KEYS = {
    ArrowLeft: "Left", a: "Left",
    ArrowRight: "Right", d: "Right",
    ArrowUp: "Forward", w: "Forward",
    ArrowDown: "Back", s: "Back",
    g: "Good", b: "Bad", o: "Override",
    " ": "Continue", c: "Continue",
  };
  // W3C "standard" gamepad mapping: button index -> console button.
  const PAD = { 12: "Forward", 13: "Back", 14: "Left", 15: "Right", 0: "Good", 1: "Bad", 2: "Override", 3: "Continue", 9: "Continue" };

  const params = new URLSearchParams(location.search);
  const token = params.get("token") || sessionStorage.getItem("sa-token") || "";
  if (params.get("token")) sessionStorage.setItem("sa-token", token);
  let client = sessionStorage.getItem("sa-client");
  if (!client) {
    const bytes = new Uint8Array(16);
    crypto.getRandomValues(bytes);
    client = Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
    sessionStorage.setItem("sa-client", client);
  }

  const $ = (id) => document.getElementById(id);
  const buttons = {};
  document.querySelectorAll("button[data-button]").forEach((el) => { buttons[el.dataset.button] = el; });

  // What the page knows; exposed for tests and for the curious experimenter.
  const api = {
    state: null, you: null, control: null, phases: [], refusals: [], socket: null,
    send: (message) => send(message),
  };
  window.saConsole = api;

  let socket = null;
  let retry = 500;
  let sentFor = null; // prompt id whose answer is in flight
  let closedForGood = false;

  // ------------------------------------------------------------------ connection

  function connect() {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    socket = new WebSocket(`${scheme}//${location.host}/ws?token=${encodeURIComponent(token)}`);
    api.socket = socket;
    document.body.dataset.connection = "connecting";
    socket.addEventListener("open", () => {
      retry = 500;
      document.body.dataset.connection = "open";
      showConnection("");
      send({ type: "hello", client });
    });
    socket.addEventListener("message", (event) => receive(JSON.parse(event.data)));
    socket.addEventListener("close", (event) => {
      document.body.dataset.connection = "closed";
      sentFor = null;
      if (event.code === 1008) {
        closedForGood = true;
        showConnection(`The console refused this page: ${event.reason || "policy violation"}. If it was restarted, open the URL that \`shared-autonomy serve\` printed (serve --keep-token keeps one URL across restarts).`);
        render();
        return;
      }
      showConnection("Connection lost: reconnecting… (nothing is lost: the robot waits for you)");
      render();
      setTimeout(connect, retry);
      retry = Math.min(retry * 2, 5000);
    });
  }

  function send(message) {
    if (!socket || socket.readyState !== WebSocket.OPEN) return false;
    socket.send(typeof message === "string" ? message : JSON.stringify(message));
    return true;
  }

  function receive(message) {
    if (message.type === "state") {
      const previous = api.state;
      // A restarted console (another boot) counts its versions from 0 again.
      const stale = previous && previous.boot === message.state.boot;
      if (stale && message.state.version < previous.version) return;
      api.state = message.state;
      api.you = message.you;
      api.control = message.control;
      if (!previous || previous.phase !== message.state.phase) api.phases.push(message.state.phase);
      const open = message.state.prompt ? message.state.prompt.id : null;
      if (sentFor !== null && sentFor !== open) sentFor = null;
      render();
    } else if (message.type === "refused") {
      api.refusals.push(message.reason);
      $("refusal").textContent = `Refused: ${message.reason}`;
      sentFor = null;
      render();
    } else if (message.type === "accepted") {
      $("refusal").textContent = "";
    }
  }

  function showConnection(text) {
    const el = $("connection");
    el.textContent = text;
    el.hidden = !text;
  }

  // ------------------------------------------------------------------ answering

  function press(name) {
    const state = api.state;
    const el = buttons[name];
    if (state && state.phase === "gate" && name === "Continue" && !el.disabled) {
      send({ type: "proceed" });
      return;
    }
    if (!state || !state.prompt || el.disabled) return;
    const prompt = state.prompt;
    // One press each, as the server composes them (protocol.compose): Good +1, Bad -1 (the
    // action runs), Override rejects it (rated -1 where the prompt takes a rating).
    const answer = { type: "signals", prompt: prompt.id, override: false, rating: 0, direct_action: null };
    if (name === "Good") answer.rating = 1;
    else if (name === "Bad") answer.rating = -1;
    else if (name === "Override") {
      answer.override = true;
      answer.rating = prompt.moment === "proposal" && prompt.allowed.rating ? -1 : 0;
    } else if (name !== "Continue") answer.direct_action = DIRECTIONS.indexOf(name);
    if (send(answer)) { sentFor = prompt.id; render(); }
  }

  Object.entries(buttons).forEach(([name, el]) => {
    el.addEventListener("click", (event) => {
      press(name);
      // A mouse click leaves focus on the button; drop it so Space means Continue again.
      if (event.detail > 0) el.blur();
    });
  });

  document.addEventListener("keydown", (event) => {
    if (event.repeat || event.altKey || event.ctrlKey || event.metaKey) return;
    const target = event.target;
    if (target instanceof HTMLInputElement || target instanceof HTMLTextAreaElement) return;
    const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
    if ((key === " " || key === "Enter") && target instanceof HTMLButtonElement) return; // native
    const name = KEYS[key];
    if (!name) return;
    event.preventDefault();
    press(name);
  });

  $("take-control").addEventListener("click", () => send({ type: "take_control" }));

  // ------------------------------------------------------------------ gamepad

  const padState = new Map();
  let polling = false;
  function pollPads() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    let any = false;
    for (const pad of pads) {
      if (!pad) continue;
      any = true;
      const before = padState.get(pad.index) || [];
      const now = pad.buttons.map((b) => (typeof b === "object" ? b.pressed : b > 0.5));
      now.forEach((down, index) => {
        if (down && !before[index] && PAD[index] !== undefined) press(PAD[index]);
      });
      padState.set(pad.index, now);
    }
    if (any) requestAnimationFrame(pollPads);
    else polling = false;
  }
  window.addEventListener("gamepadconnected", (event) => {
    $("gamepad").textContent = `Gamepad: ${event.gamepad.id} (D-pad = directions, A = Good, B = Bad, X = Override, Y/Start = Continue)`;
    if (!polling) { polling = true; requestAnimationFrame(pollPads); }
  });
  window.addEventListener("gamepaddisconnected", () => {
    $("gamepad").textContent = "Gamepad: disconnected";
  });

  // ------------------------------------------------------------------ questionnaire

  let questionnaireFor = null;
  function renderQuestionnaire(q) {
    const panel = $("questionnaire-panel");
    panel.hidden = !q;
    if (!q) { questionnaireFor = null; return; }
    if (questionnaireFor === q.run) return;
    questionnaireFor = q.run;
    $("questionnaire-title").textContent = "About this part";
    const holder = $("questionnaire-items");
    holder.replaceChildren();
    for (const { item, text } of q.items) {
      const fieldset = document.createElement("fieldset");
      fieldset.className = "likert";
      const legend = document.createElement("legend");
      legend.textContent = `${item}. ${text}`;
      fieldset.append(legend);
      for (let score = q.scale[0]; score <= q.scale[1]; score += 1) {
        const label = document.createElement("label");
        const input = document.createElement("input");
        input.type = "radio";
        input.name = `item-${item}`;
        input.value = String(score);
        input.addEventListener("change", checkQuestionnaire);
        label.append(input, document.createTextNode(String(score)));
        fieldset.append(label);
      }
      holder.append(fieldset);
    }
    if (q.tlx) {
      const [low, high, step] = q.tlx_range;
      const intro = document.createElement("p");
      intro.textContent = `How was the workload? Move each slider (${low} to ${high}).`;
      holder.append(intro);
      for (const { scale, text, low: lowText, high: highText } of q.tlx) {
        const fieldset = document.createElement("fieldset");
        fieldset.className = "tlx";
        const legend = document.createElement("legend");
        legend.textContent = text;
        const input = document.createElement("input");
        input.type = "range";
        input.name = `tlx-${scale}`;
        input.min = String(low);
        input.max = String(high);
        input.step = String(step);
        input.value = String((low + high) / 2);
        input.setAttribute("aria-label", text);
        input.dataset.touched = "";
        const shown = document.createElement("output");
        shown.textContent = "not yet rated";
        input.addEventListener("input", () => {
          input.dataset.touched = "yes";
          shown.textContent = input.value;
          checkQuestionnaire();
        });
        const ends = document.createElement("span");
        ends.className = "tlx-ends";
        ends.textContent = `${lowText} — ${highText}`;
        fieldset.append(legend, input, shown, ends);
        holder.append(fieldset);
      }
    }
    if (q.comment) {
      const label = document.createElement("label");
      label.className = "comment";
      label.textContent = "Anything you would like to tell us about this part (optional):";
      const box = document.createElement("textarea");
      box.id = "questionnaire-comment";
      box.maxLength = q.comment_max;
      box.rows = 3;
      label.append(box);
      holder.append(label);
    }
    checkQuestionnaire();
    panel.scrollIntoView({ block: "start" });
    const first = holder.querySelector("input");
    if (first) first.focus({ preventScroll: true });
  }
  function questionnaireScores() {
    const q = api.state && api.state.questionnaire;
    if (!q) return null;
    const scores = q.items.map(({ item }) => {
      const chosen = document.querySelector(`input[name="item-${item}"]:checked`);
      return chosen ? Number(chosen.value) : null;
    });
    return scores.every((s) => s !== null) ? scores : null;
  }
  function questionnaireTlx() {
    const q = api.state && api.state.questionnaire;
    if (!q || !q.tlx) return null;
    const ratings = q.tlx.map(({ scale }) => {
      const input = document.querySelector(`input[name="tlx-${scale}"]`);
      return input && input.dataset.touched ? Number(input.value) : null;
    });
    return ratings.every((r) => r !== null) ? ratings : null;
  }
  function checkQuestionnaire() {
    const q = api.state && api.state.questionnaire;
    const tlxDone = !q || !q.tlx || questionnaireTlx() !== null;
    const ok = questionnaireScores() !== null && tlxDone && api.you && api.you.control;
    $("questionnaire-submit").disabled = !ok;
  }
  $("questionnaire").addEventListener("submit", (event) => {
    event.preventDefault();
    const scores = questionnaireScores();
    const q = api.state && api.state.questionnaire;
    if (!scores || !q) return;
    const answer = { type: "questionnaire", run: q.run, scores };
    if (q.tlx) {
      const tlx = questionnaireTlx();
      if (!tlx) return;
      answer.tlx = tlx;
    }
    if (q.comment) answer.comment = $("questionnaire-comment").value;
    send(answer);
  });

  // ------------------------------------------------------------------ drawing

  const SVG = "http://www.w3.org/2000/svg";
  function node(name, attrs, parent) {
    const el = document.createElementNS(SVG, name);
    for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, String(v));
    if (parent) parent.append(el);
    return el;
  }

  function geometry(layout) {
    const width = (layout.sector_width_deg * Math.PI) / 180;
    const mid = (layout.sectors[0] + layout.sectors[1]) / 2;
    const phi = (theta) => Math.PI / 2 + (theta - mid) * width; // L (θ+1) is to the left
    const point = (rho, angle) => [rho * Math.cos(angle), -rho * Math.sin(angle)];
    const radius = (r) => layout.inner_radius + r * layout.ring_width;
    const centre = ([r, theta]) => point(radius(r + 0.5), phi(theta));
    return { width, phi, point, radius, centre };
  }

  // The cells, the base and the arrow heads depend on the layout only: drawn once per layout.
  // What moves (objects, goal, arrows, end-effector) is redrawn only when it changed.
  let drawnLayout = null;
  let drawnScene = null;

  function drawWorld(state) {
    const svg = $("world");
    const layout = state.layout;
    const layoutKey = JSON.stringify(layout);
    if (layoutKey !== drawnLayout) {
      svg.querySelectorAll(":scope > :not(desc)").forEach((el) => el.remove());
      drawLayout(svg, layout);
      drawnLayout = layoutKey;
      drawnScene = null;
    }
    const prompt = state.prompt;
    const scene = { world: state.world, prompt: prompt && { moment: prompt.moment, proposal: prompt.proposal, overridden: prompt.overridden, goal: prompt.goal, plan: prompt.plan } };
    const sceneKey = JSON.stringify(scene);
    if (sceneKey === drawnScene) return;
    drawnScene = sceneKey;
    const old = svg.querySelector(":scope > g.scene");
    if (old) old.remove();
    drawScene(node("g", { class: "scene" }, svg), layout, state.world, prompt);
  }

  function drawLayout(svg, layout) {
    const g = geometry(layout);
    const xs = [0], ys = [0];
    for (let t = layout.sectors[0] - 0.5; t <= layout.sectors[1] + 0.5; t += 0.25) {
      for (const rho of [layout.inner_radius, g.radius(layout.rings)]) {
        const [x, y] = g.point(rho, g.phi(t));
        xs.push(x); ys.push(y);
      }
    }
    const pad = layout.ring_width * 0.4;
    const [x0, x1, y0, y1] = [Math.min(...xs) - pad, Math.max(...xs) + pad, Math.min(...ys) - pad, Math.max(...ys) + pad];
    svg.setAttribute("viewBox", `${x0} ${y0} ${x1 - x0} ${y1 - y0}`);
    const unit = layout.ring_width;
    const cells = node("g", { class: "cells" }, svg);
    for (let r = 0; r < layout.rings; r += 1) {
      for (let t = layout.sectors[0]; t <= layout.sectors[1]; t += 1) {
        const a0 = g.phi(t - 0.5), a1 = g.phi(t + 0.5);
        const [ix0, iy0] = g.point(g.radius(r), a0), [ix1, iy1] = g.point(g.radius(r), a1);
        const [ox0, oy0] = g.point(g.radius(r + 1), a0), [ox1, oy1] = g.point(g.radius(r + 1), a1);
        const ri = g.radius(r), ro = g.radius(r + 1);
        const isStorage = r === layout.storage[0] && t === layout.storage[1];
        const path = node("path", {
          d: `M${ix0} ${iy0} L${ox0} ${oy0} A${ro} ${ro} 0 0 0 ${ox1} ${oy1} L${ix1} ${iy1} A${ri} ${ri} 0 0 1 ${ix0} ${iy0} Z`,
          class: `cell${(r + t) % 2 ? " odd" : ""}${isStorage ? " storage" : ""}`,
          "stroke-width": unit * (isStorage ? 0.05 : 0.03),
          "data-cell": `${r},${t}`,
        }, cells);
        node("title", {}, path).textContent = `ring ${r}, sector ${t}${isStorage ? " (storage)" : ""}`;
      }
    }
    const base = node("rect", { x: -unit * 0.3, y: -unit * 0.3, width: unit * 0.6, height: unit * 0.6, class: "base" }, svg);
    node("title", {}, base).textContent = "machine base";
    const [sx, sy] = g.centre(layout.storage);
    node("text", { x: sx, y: sy + unit * 0.38, class: "storage-label", "font-size": unit * 0.22, "text-anchor": "middle" }, svg).textContent = "storage";
    const defs = node("defs", {}, svg);
    for (const cls of ["proposal", "overridden"]) {
      const marker = node("marker", { id: `head-${cls}`, viewBox: "0 0 10 10", refX: 5, refY: 5, markerWidth: 4, markerHeight: 4, orient: "auto-start-reverse" }, defs);
      node("path", { d: "M0 0 L10 5 L0 10 z", class: `arrow-head ${cls}` }, marker);
    }
  }

  function drawScene(svg, layout, world, prompt) {
    const g = geometry(layout);
    const unit = layout.ring_width;
    for (const cell of world.remaining) {
      const [x, y] = g.centre(cell);
      const obj = node("circle", { cx: x, cy: y, r: unit * 0.22, class: "object", "data-cell": `${cell[0]},${cell[1]}` }, svg);
      node("title", {}, obj).textContent = `object at ring ${cell[0]}, sector ${cell[1]}`;
    }
    if (prompt && prompt.goal) {
      const [x, y] = g.centre(prompt.goal);
      node("circle", { cx: x, cy: y, r: unit * 0.34, class: "goal", "stroke-width": unit * 0.05, "stroke-dasharray": `${unit * 0.12} ${unit * 0.08}` }, svg);
    }
    const [ex, ey] = g.centre(world.cell);
    // The autonomy's plan: where the robot goes from here if nobody steps in (the proposal's
    // cell first), a dotted line through the cell centres, under the arrows.
    if (prompt && prompt.moment === "proposal" && prompt.plan && prompt.plan.length > 0) {
      const points = [[ex, ey], ...prompt.plan.map((c) => g.centre(c))];
      const plan = node("polyline", {
        points: points.map(([x, y]) => `${x},${y}`).join(" "),
        class: "plan",
        "stroke-width": unit * 0.07,
        "stroke-dasharray": `${unit * 0.01} ${unit * 0.12}`,
        "data-cells": prompt.plan.map((c) => `${c[0]},${c[1]}`).join(" "),
      }, svg);
      node("title", {}, plan).textContent = "the robot's plan: " +
        prompt.plan.map((c) => `ring ${c[0]}, sector ${c[1]}`).join(" → ");
    }
    const arrow = (code, cls) => {
      const delta = [[0, 1], [0, -1], [1, 0], [-1, 0]][code];
      const [tx, ty] = g.centre([world.cell[0] + delta[0], world.cell[1] + delta[1]]);
      const k = 0.72;
      return node("line", { x1: ex, y1: ey, x2: ex + (tx - ex) * k, y2: ey + (ty - ey) * k, class: cls, "stroke-width": unit * 0.08, "marker-end": `url(#head-${cls})` }, svg);
    };
    if (prompt) {
      for (const code of prompt.overridden) arrow(code, "overridden").setAttribute("stroke-dasharray", `${unit * 0.08} ${unit * 0.06}`);
      if (prompt.moment === "proposal" && prompt.proposal !== null) arrow(prompt.proposal, "proposal");
    }
    const effector = node("circle", { cx: ex, cy: ey, r: unit * 0.16, class: "effector", "stroke-width": unit * 0.03, "data-cell": `${world.cell[0]},${world.cell[1]}` }, svg);
    node("title", {}, effector).textContent = `end-effector at ring ${world.cell[0]}, sector ${world.cell[1]}, carrying ${world.carried}`;
    if (world.carried > 0) {
      node("text", { x: ex, y: ey + unit * 0.07, class: "carried-count", "font-size": unit * 0.2, "text-anchor": "middle" }, svg).textContent = String(world.carried);
    }
  }

  const drawBars = window.saBars;

  // ------------------------------------------------------------------ rendering

  function render() {
    const state = api.state;
    if (!state) return;
    const you = api.you || { control: false, why: "", greeted: false };
    const prompt = state.prompt;
    document.body.dataset.phase = state.phase;
    document.body.dataset.prompt = prompt ? String(prompt.id) : "";
    document.body.dataset.moment = prompt ? prompt.moment : "";
    $("participant").textContent = state.participant ? `Participant ${state.participant}` : "";
    $("briefing-text").textContent = state.briefing;
    const p = state.progress;
    const parts = [];
    if (p) parts.push(p.practice ? "Practice" : `Part ${p.part} of ${p.parts}`);
    if (state.episode !== null && p) parts.push(`Episode ${state.episode} of ${p.episodes}`);
    if (prompt) parts.push(`step ${prompt.step + 1}`);
    $("progress").textContent = parts.join(" · ") || "Waiting for the study to start…";
    $("paused").hidden = !state.paused;
    $("legend-goal").hidden = !state.bars;
    $("role").textContent = closedForGood
      ? "This page no longer operates the console."
      : (you.control ? "You hold control." : you.why);
    $("notice").textContent = state.notice || "";
    $("notice").hidden = !state.notice;
    $("take-control").hidden = you.control || !you.greeted || (api.control && api.control.held) || closedForGood;

    drawWorld(state);
    const w = state.world;
    $("carried").textContent = `Carried: ${w.carried} of ${w.capacity}`;
    $("remaining").textContent = `Objects left: ${w.remaining.length}`;

    const proposal = $("proposal");
    if (prompt && prompt.moment === "proposal") {
      proposal.textContent = prompt.overridden.length
        ? `${prompt.proposal_name} (its next choice after your override)`
        : prompt.proposal_name;
    } else if (prompt && prompt.moment === "after_override") {
      proposal.textContent = `Overridden: ${prompt.overridden.map((c) => DIRECTIONS[c]).join(", ")}`;
    } else if (prompt) {
      proposal.textContent = "Waiting for your direction or Continue";
    } else {
      proposal.textContent = "—";
    }
    const bars = $("bars");
    if (prompt && prompt.probs) {
      bars.hidden = false;
      const shft = prompt.shft && prompt.prior;
      drawBars($("prior-bars"), shft ? prompt.prior : prompt.probs, shft ? null : prompt.proposal);
      $("prior-title").textContent = shft ? "Before your input" : "The robot's estimate";
      $("posterior-group").hidden = !shft;
      if (shft) drawBars($("posterior-bars"), prompt.probs, prompt.proposal);
    } else {
      bars.hidden = true;
    }

    $("instruction").textContent = prompt || state.phase === "gate" ? state.message : "";
    if (state.paused) $("instruction").textContent = "Paused: please wait.";
    const hints = new Map();
    const live = you.control && !closedForGood && document.body.dataset.connection === "open";
    for (const name of ORDER) {
      const el = buttons[name];
      const b = state.buttons[name];
      let enabled = b.enabled && live && sentFor === null;
      let hint = b.hint;
      if (b.enabled && !live) hint = closedForGood ? "the console refused this page" : (you.control ? "not connected" : you.why);
      else if (b.enabled && sentFor !== null) hint = "your answer is on its way";
      el.disabled = !enabled;
      el.title = enabled ? "" : hint;
      if (!enabled && hint) {
        if (!hints.has(hint)) hints.set(hint, []);
        hints.get(hint).push(name);
      }
    }
    const list = $("hints");
    list.replaceChildren();
    let index = 0;
    for (const [hint, names] of hints) {
      const li = document.createElement("li");
      li.id = `hint-${index}`;
      index += 1;
      li.textContent = `${names.length === ORDER.length ? "All buttons" : names.join(", ")}: ${hint}`;
      list.append(li);
      for (const name of names) buttons[name].setAttribute("aria-describedby", li.id);
    }
    for (const [name, el] of Object.entries(buttons)) {
      if (!el.disabled) el.removeAttribute("aria-describedby");
      void name;
    }
    $("last-answer").textContent = state.last_answer ? `Your last answer: ${state.last_answer}` : "";

    const learning = $("learning");
    learning.hidden = state.phase !== "learning" && state.phase !== "report";
    $("learning-text").textContent = state.message;

    renderQuestionnaire(state.questionnaire);
    checkQuestionnaire();

    const c = state.counters;
    $("count-steps").textContent = c.n_steps;
    $("count-overrides").textContent = c.n_overrides;
    $("count-positive").textContent = c.n_positive;
    $("count-negative").textContent = c.n_negative;
    $("count-direct").textContent = c.n_direct;
    $("status-message").textContent = prompt ? "" : state.message;
  }

  connect();
})();
