// The probability bars of one policy output (L, R, F, B), shared by the participant's page
// and the experimenter's dashboard: window.saBars(holder, values, highlight).
"use strict";

window.saBars = (holder, values, highlight) => {
  const DIRECTIONS = ["Left", "Right", "Forward", "Back"];
  const SHORT = ["L", "R", "F", "B"];
  holder.replaceChildren();
  if (!values) return;
  values.forEach((value, code) => {
    const row = document.createElement("div");
    row.className = `bar-row${code === highlight ? " chosen" : ""}`;
    row.setAttribute("role", "listitem");
    row.setAttribute("aria-label", `${DIRECTIONS[code]} ${value.toFixed(2)}`);
    const label = document.createElement("span");
    label.className = "bar-label";
    label.textContent = SHORT[code];
    const track = document.createElement("span");
    track.className = "bar-track";
    const bar = document.createElement("span");
    bar.className = "bar";
    bar.style.width = `${Math.round(value * 100)}%`;
    track.append(bar);
    const number = document.createElement("span");
    number.className = "bar-value";
    number.textContent = value.toFixed(2);
    row.append(label, track, number);
    holder.append(row);
  });
};
