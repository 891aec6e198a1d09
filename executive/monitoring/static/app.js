// The macgyver monitor page: draws each {status, snapshot} that /events sends.
"use strict";

const $ = (id) => document.getElementById(id);

function el(tag, attrs, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (key === "class") node.className = value; else node.setAttribute(key, value);
  }
  for (const child of children) {
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

function score(value) { return value === null ? "-inf" : value.toFixed(3); }

function drawTree(snapshot) {
  const nodes = snapshot.tree;
  const states = snapshot.nodes;
  function item(id) {
    const status = states[id].status;
    const classes = [status];
    if (id === snapshot.tip) classes.push("tip");
    if (snapshot.tip_path.includes(id)) classes.push("on-path");
    const label = el("span", { class: "node" },
      el("span", { class: "badge" }, status[0]),
      nodes[id].name,
      el("span", { class: "behaviour" }, nodes[id].behaviour));
    if (states[id].feedback) label.append(el("span", { class: "feedback" }, states[id].feedback));
    const li = el("li", { class: classes.join(" "), "data-id": id, "data-status": status }, label);
    if (nodes[id].children.length) {
      const ul = el("ul");
      for (const child of nodes[id].children) ul.append(item(child));
      li.append(ul);
    }
    return li;
  }
  $("tree").replaceChildren(item(0));
  const tip = snapshot.tip === null ? null : nodes[snapshot.tip];
  $("tip").textContent = tip ? tip.name : "(none)";
  $("tip").dataset.status = snapshot.tip === null ? "" : states[snapshot.tip].status;
  $("tip-feedback").textContent = snapshot.tip === null ? "" : states[snapshot.tip].feedback;
}

function drawRanking(snapshot) {
  const trying = snapshot.candidate ? snapshot.candidate.rank : null;
  const tried = new Map(snapshot.attempts.map((a) => [a.rank, a.outcome]));
  const rows = snapshot.ranking.top.map((entry) => {
    const terms = Object.entries(entry.terms).map(([k, v]) => `${k} ${score(v)}`).join(", ");
    const how = entry.attachment ? ` (${entry.attachment})` : "";
    const cls = entry.rank === trying ? "trying" : (tried.get(entry.rank) || "");
    return el("tr", { class: cls }, el("td", {}, entry.rank),
      el("td", {}, `${entry.kind} ${entry.objects.join("+")}${how}`),
      el("td", {}, score(entry.score)), el("td", {}, terms));
  });
  $("ranking").tBodies[0].replaceChildren(...rows);
  $("ranking-size").textContent = `(top ${snapshot.ranking.top.length} of ${snapshot.ranking.size})`;
}

function drawAttempts(snapshot) {
  const rows = snapshot.attempts.map((a) => el("tr", { class: a.outcome },
    el("td", {}, a.rank), el("td", {}, `${a.kind} ${a.objects.join("+")}`),
    el("td", {}, a.outcome), el("td", {}, a.reason), el("td", {}, a.seconds.toFixed(1))));
  if (snapshot.candidate) {
    const c = snapshot.candidate;
    rows.push(el("tr", { class: "trying" }, el("td", {}, c.rank),
      el("td", {}, `${c.kind} ${c.objects.join("+")}`), el("td", {}, "trying"),
      el("td", {}, ""), el("td", {}, "")));
  }
  $("attempts").tBodies[0].replaceChildren(...rows);
  const fault = snapshot.fault;
  $("fault").textContent = fault ? `device fault: ${fault.device} ${fault.operation}: ${fault.message}` : "";
}

function drawHeader(snapshot) {
  $("run").textContent = `${snapshot.robot} · ${snapshot.action} (${snapshot.strategy}) · run ${snapshot.run_id}`;
  $("state").textContent = snapshot.state;
  $("state").className = `state ${snapshot.state}`;
  $("elapsed").textContent = `${snapshot.elapsed.toFixed(1)} s`;
  const t = snapshot.ticks;
  $("ticks").textContent = `ticks ${t.count}, last ${t.last_ms.toFixed(2)} ms, mean ${t.mean_ms.toFixed(2)} ms, max ${t.max_ms.toFixed(2)} ms`;
  const outcome = snapshot.outcome;
  const box = $("outcome");
  if (!outcome) { box.textContent = ""; box.className = "outcome"; box.dataset.result = ""; return; }
  const verdict = outcome.success ? "success" : (outcome.aborted ? "aborted" : "failed");
  const solution = outcome.solution ? ` with ${outcome.solution.label}` : "";
  box.textContent = `${verdict}${solution}: ${outcome.end_reason}`;
  box.className = `outcome ${outcome.success ? "success" : "failure"}`;
  box.dataset.result = verdict;
}

function drawSource(status) {
  const box = $("source");
  box.classList.remove("gone");
  if (status.source === "replay") {
    box.textContent = `replay of ${status.path}`;
    $("controls").hidden = false;
    $("toggle").textContent = status.paused ? "play" : "pause";
    $("position").textContent = `${status.position + 1}/${status.count} · ${status.offset.toFixed(1)} of ${status.duration.toFixed(1)} s`;
    if (document.activeElement !== $("seek")) {
      $("seek").value = status.duration > 0 ? Math.round(1000 * status.offset / status.duration) : 0;
    }
  } else if (status.alive) {
    box.textContent = `live: executive of ${status.robot}`;
  } else {
    box.classList.add("gone");
    box.textContent = status.seen
      ? `the executive of ${status.robot} went away; waiting for it to come back`
      : `waiting for an executive of ${status.robot}`;
  }
}

function draw(message) {
  drawSource(message.status || {});
  const snapshot = message.snapshot;
  if (!snapshot) return;
  drawHeader(snapshot);
  drawTree(snapshot);
  drawRanking(snapshot);
  drawAttempts(snapshot);
  document.body.dataset.seq = snapshot.seq;
  document.body.dataset.state = snapshot.state;
}

function control(command, value) {
  const query = value === undefined ? "" : `?value=${value}`;
  fetch(`/replay/${command}${query}`, { method: "POST" });
}

for (const button of document.querySelectorAll("#controls button")) {
  button.addEventListener("click", () => control(button.dataset.command));
}
$("seek").addEventListener("change", (event) => control("seek", event.target.value / 1000));

const events = new EventSource("/events");
events.onmessage = (event) => draw(JSON.parse(event.data));
events.onerror = () => {
  $("source").textContent = "connection to the monitor lost; retrying…";
  $("source").classList.add("gone");
};
