"""CSS and JavaScript of the offline HTML report (plain strings, no external files).

The player only draws: every coordinate it uses was computed in Python by
:func:`equilibrist.viz.geometry.robot_geometry` (the kinematics (1.1)) and embedded as
JSON, so there is one physics definition.
"""

from __future__ import annotations

CSS = r"""
:root { --ink:#222; --muted:#666; --line:#d8d8d8; --match:#e3f4e1; --match-ink:#1e6b22;
        --erratum:#fde7d9; --erratum-ink:#a8431a; --other:#f1f1f1; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: var(--ink); margin: 0 auto; max-width: 1100px; padding: 1em 1.5em 3em; }
h1 { font-size: 1.6em; margin-bottom: .2em; }
h2 { font-size: 1.25em; margin-top: 1.8em; border-bottom: 1px solid var(--line); }
p.meta { color: var(--muted); margin-top: 0; }
table { border-collapse: collapse; font-size: .92em; margin: .5em 0; }
th, td { border-bottom: 1px solid var(--line); padding: .25em .6em; text-align: left;
         vertical-align: top; }
td.num { text-align: right; font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace;
         white-space: nowrap; }
tr.status-match td.status { background: var(--match); color: var(--match-ink); font-weight: 600; }
tr.status-erratum td.status { background: var(--erratum); color: var(--erratum-ink);
                              font-weight: 600; }
tr.status-other td.status { background: var(--other); }
.tables { display: flex; flex-wrap: wrap; gap: 2em; }
figure { margin: 1em 0; }
figure img { max-width: 100%; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: .9em; }
#player { border: 1px solid var(--line); border-radius: 6px; padding: .8em; display: inline-block;
          max-width: 100%; }
.controls { display: flex; flex-wrap: wrap; align-items: center; gap: .8em; margin-bottom: .6em; }
.controls button { min-width: 5.5em; font-size: 1em; padding: .25em .8em; }
#scrub { width: 22em; max-width: 60vw; }
#clock { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; min-width: 9em; }
#canvas { display: block; max-width: 100%; height: auto; background: #fff;
          border: 1px solid #eee; }
#vtext { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; min-width: 8em; }
#vtext.saturated { color: #d62728; font-weight: 600; }
"""

JS = r"""
(function () {
  "use strict";
  var DATA = JSON.parse(document.getElementById("equilibrist-data").textContent);
  var C = DATA.colors;
  var canvas = document.getElementById("canvas");
  var ctx = canvas.getContext("2d");
  var playBtn = document.getElementById("play");
  var scrub = document.getElementById("scrub");
  var speedSel = document.getElementById("speed");
  var trajSel = document.getElementById("trajectory");
  var clock = document.getElementById("clock");
  var vtext = document.getElementById("vtext");

  var traj = null, frame = 0, playing = false, speed = 1.0, drawnFrames = 0;
  var simTime = 0.0, lastTs = null, current = null;

  function pt(name, i) { var a = traj.points[name]; return [a[2 * i], a[2 * i + 1]]; }

  function transform(i) {
    var w = traj.windows, x0 = w[4 * i], x1 = w[4 * i + 1], z0 = w[4 * i + 2], z1 = w[4 * i + 3];
    var s = Math.min(canvas.width / (x1 - x0), (canvas.height - 40) / (z1 - z0));
    var cx = 0.5 * (x0 + x1), cz = 0.5 * (z0 + z1);
    var px = canvas.width / 2, pz = (canvas.height - 40) / 2;
    return {
      s: s, x0: cx - px / s, x1: cx + px / s,
      f: function (p) { return [px + (p[0] - cx) * s, pz - (p[1] - cz) * s]; }
    };
  }

  function line(T, p, q, color, width) {
    var a = T.f(p), b = T.f(q);
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.lineCap = "butt";
    ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
  }

  function circle(T, c, r, fill, edge, width) {
    var a = T.f(c);
    ctx.beginPath(); ctx.arc(a[0], a[1], r * T.s, 0, 2 * Math.PI);
    ctx.fillStyle = fill; ctx.fill();
    ctx.strokeStyle = edge; ctx.lineWidth = width; ctx.stroke();
  }

  function label(T, p, text, dx, dy, color) {
    var a = T.f(p);
    ctx.fillStyle = color; ctx.font = "12px sans-serif"; ctx.textBaseline = "middle";
    ctx.fillText(text, a[0] + dx, a[1] - dy);
  }

  function draw() {
    var i = frame, T = transform(i);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
    // floor and hatch marks (they make rolling visible when the camera follows)
    line(T, [T.x0, 0], [T.x1, 0], C.floor, 2);
    var h = DATA.hatch, d = 0.6 * h;
    for (var x = Math.floor(T.x0 / h) * h; x < T.x1 + 2 * d; x += h) {
      line(T, [x, 0], [x - d, -d], C.hatch, 1);
    }
    circle(T, pt("G", i), traj.R, C.cylinder, C.cylinder_edge, 1.5);
    line(T, pt("G", i), pt("cylinder_mark", i), C.mark, 1.5);
    line(T, pt("O_prime", i), pt("B", i), C.rod, 3);
    line(T, pt("D", i), pt("E", i), C.board, 5);
    circle(T, pt("B", i), traj.flywheel_radius, C.flywheel, C.flywheel_edge, 2);
    line(T, pt("B", i), pt("spoke", i), C.spoke, 2);
    var b = T.f(pt("B", i));
    ctx.beginPath(); ctx.arc(b[0], b[1], 3.5, 0, 2 * Math.PI); ctx.fillStyle = C.B; ctx.fill();
    var c = T.f(pt("C", i));
    ctx.beginPath(); ctx.arc(c[0], c[1], 5, 0, 2 * Math.PI);
    ctx.fillStyle = "#ffffff"; ctx.fill(); ctx.strokeStyle = C.C; ctx.lineWidth = 2; ctx.stroke();
    label(T, pt("C", i), "C", 9, 0, C.C);
    label(T, pt("B", i), "B", 9, 9, C.text);
    label(T, pt("O_prime", i), "O'", 7, 6, C.text);
    label(T, pt("G", i), "G", -18, -4, C.text);
    label(T, pt("D", i), "D", -14, -14, C.text);
    label(T, pt("E", i), "E", 4, -14, C.text);
    // clock and voltage bar, drawn on the canvas too so a screenshot carries them
    var t = traj.t[i], u = traj.u[i], u0 = DATA.u0;
    var sat = Math.abs(u) >= (1 - 1e-9) * u0;
    var tTxt = "t = " + t.toFixed(3) + " s";
    ctx.fillStyle = C.text; ctx.font = "16px monospace"; ctx.textBaseline = "top";
    ctx.fillText(tTxt, 10, 10);
    ctx.font = "12px sans-serif"; ctx.fillStyle = "#666666";
    ctx.fillText(speed + "x", canvas.width - 40, 12);
    var bw = canvas.width * 0.5, bx = (canvas.width - bw) / 2, by = canvas.height - 28, bh = 14;
    var frac = Math.max(-1, Math.min(1, u / u0));
    ctx.strokeStyle = "#999999"; ctx.lineWidth = 1; ctx.strokeRect(bx, by, bw, bh);
    ctx.fillStyle = sat ? DATA.saturated_color : "#2b7bba";
    var x0 = bx + bw / 2, x1 = x0 + frac * bw / 2;
    ctx.fillRect(Math.min(x0, x1), by, Math.abs(x1 - x0), bh);
    ctx.strokeStyle = "#333333";
    ctx.beginPath(); ctx.moveTo(x0, by); ctx.lineTo(x0, by + bh); ctx.stroke();
    ctx.fillStyle = sat ? DATA.saturated_color : C.text; ctx.font = "12px monospace";
    ctx.textBaseline = "middle";
    var uTxt = (u >= 0 ? "+" : "") + u.toFixed(2) + " V" + (sat ? " sat" : "");
    ctx.fillText(uTxt, bx + bw + 10, by + bh / 2);
    ctx.fillStyle = C.text; ctx.fillText("u/u0", bx - 40, by + bh / 2);

    clock.textContent = tTxt;
    vtext.textContent = "u = " + uTxt; vtext.className = sat ? "saturated" : "";
    scrub.value = String(i);
    current = { frame: i, t: t, u: u, alpha: traj.alpha[i], beta: traj.beta[i], phi: traj.phi[i],
                saturated: sat, trajectory: traj.name };
    drawnFrames += 1;
  }

  function setFrame(i) {
    frame = Math.max(0, Math.min(traj.n - 1, i | 0));
    draw();
  }

  function tick(ts) {
    if (!playing) { return; }
    if (lastTs === null) { lastTs = ts; }
    simTime += (ts - lastTs) / 1000 * speed;
    lastTs = ts;
    var f = Math.floor((simTime - traj.t0) * traj.fps + 1e-9);
    if (f >= traj.n - 1) { setFrame(traj.n - 1); pause(); return; }
    if (f !== frame) { setFrame(f); }
    window.requestAnimationFrame(tick);
  }

  function play() {
    if (playing) { return; }
    if (frame >= traj.n - 1) { setFrame(0); }
    simTime = traj.t[frame]; lastTs = null; playing = true;
    playBtn.textContent = "Pause"; playBtn.setAttribute("aria-pressed", "true");
    window.requestAnimationFrame(tick);
  }

  function pause() {
    playing = false;
    playBtn.textContent = "Play"; playBtn.setAttribute("aria-pressed", "false");
  }

  function select(name) {
    if (!(name in DATA.trajectories)) { throw new Error("no trajectory " + name); }
    pause();
    traj = DATA.trajectories[name];
    trajSel.value = name;
    scrub.max = String(traj.n - 1);
    frame = 0;
    draw();
  }

  playBtn.addEventListener("click", function () { if (playing) { pause(); } else { play(); } });
  scrub.addEventListener("input", function () {
    setFrame(parseInt(scrub.value, 10));
    simTime = traj.t[frame]; lastTs = null;
  });
  speedSel.addEventListener("change", function () {
    speed = parseFloat(speedSel.value);
    if (!playing) { draw(); }
  });
  trajSel.addEventListener("change", function () { select(trajSel.value); });
  document.addEventListener("keydown", function (e) {
    if (e.target && (e.target.tagName === "INPUT" || e.target.tagName === "SELECT")) { return; }
    if (e.key === " ") { e.preventDefault(); if (playing) { pause(); } else { play(); } }
  });

  window.equilibristPlayer = {
    get frame() { return frame; },
    get nFrames() { return traj.n; },
    get drawnFrames() { return drawnFrames; },
    get playing() { return playing; },
    get speed() { return speed; },
    get trajectory() { return traj.name; },
    names: Object.keys(DATA.trajectories),
    state: function () { return Object.assign({}, current); },
    play: play, pause: pause, select: select, setFrame: setFrame
  };
  speed = parseFloat(speedSel.value);
  select(DATA.order[0]);
})();
"""
