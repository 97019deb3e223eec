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
#exaggeration { color: #c25e00; font-weight: 600; }
ol.findings { padding-left: 1.4em; }
ol.findings h3 { font-size: 1.05em; margin: 1em 0 .2em; }
ol.findings p { margin: .2em 0 .5em; max-width: 60em; }
button.show-scene { font-size: .85em; margin-left: .4em; }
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
  var exag = document.getElementById("exaggeration");
  var caption = document.getElementById("caption");
  var BAR = 40;

  var scene = null, frame = 0, playing = false, speed = 1.0, drawnFrames = 0;
  var simTime = 0.0, lastTs = null, current = null;

  function pt(P, name, i) { var a = P.points[name]; return [a[2 * i], a[2 * i + 1]]; }

  // the panel's window (x0..x1, z0..z1) mapped into canvas columns vx..vx+vw
  function transform(P, i, vx, vw) {
    var w = P.windows, x0 = w[4 * i], x1 = w[4 * i + 1], z0 = w[4 * i + 2], z1 = w[4 * i + 3];
    var hh = canvas.height - BAR;
    var s = Math.min(vw / (x1 - x0), hh / (z1 - z0));
    var cx = 0.5 * (x0 + x1), cz = 0.5 * (z0 + z1);
    var px = vx + vw / 2, pz = hh / 2;
    return {
      s: s, x0: cx - (vw / 2) / s, x1: cx + (vw / 2) / s,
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

  function uText(u, sat) {
    // to the 0.01 V shown: a voltage that rounds to zero is "0.00 V", never "-0.00 V"
    var r = Math.round(u * 100) / 100;
    var txt = r === 0 ? "0.00" : (r > 0 ? "+" : "") + r.toFixed(2);
    return txt + " V" + (sat ? " sat" : "");
  }

  function drawPanel(P, i, vx, vw, titled) {
    var T = transform(P, i, vx, vw);
    ctx.save();
    ctx.beginPath(); ctx.rect(vx, 0, vw, canvas.height); ctx.clip();
    // floor and hatch marks (they make rolling visible when the camera follows)
    line(T, [T.x0, 0], [T.x1, 0], C.floor, 2);
    var h = DATA.hatch, d = 0.6 * h;
    for (var x = Math.floor(T.x0 / h) * h; x < T.x1 + 2 * d; x += h) {
      line(T, [x, 0], [x - d, -d], C.hatch, 1);
    }
    circle(T, pt(P, "G", i), P.R, C.cylinder, C.cylinder_edge, 1.5);
    line(T, pt(P, "G", i), pt(P, "cylinder_mark", i), C.mark, 1.5);
    line(T, pt(P, "O_prime", i), pt(P, "B", i), C.rod, 3);
    line(T, pt(P, "D", i), pt(P, "E", i), C.board, 5);
    circle(T, pt(P, "B", i), P.flywheel_radius, C.flywheel, C.flywheel_edge, 2);
    line(T, pt(P, "B", i), pt(P, "spoke", i), C.spoke, 2);
    var b = T.f(pt(P, "B", i));
    ctx.beginPath(); ctx.arc(b[0], b[1], 3.5, 0, 2 * Math.PI); ctx.fillStyle = C.B; ctx.fill();
    var c = T.f(pt(P, "C", i));
    ctx.beginPath(); ctx.arc(c[0], c[1], 5, 0, 2 * Math.PI);
    ctx.fillStyle = "#ffffff"; ctx.fill(); ctx.strokeStyle = C.C; ctx.lineWidth = 2; ctx.stroke();
    label(T, pt(P, "C", i), "C", 9, 0, C.C);
    label(T, pt(P, "B", i), "B", 9, 9, C.text);
    label(T, pt(P, "O_prime", i), "O'", 7, 6, C.text);
    label(T, pt(P, "G", i), "G", -18, -4, C.text);
    label(T, pt(P, "D", i), "D", -14, -14, C.text);
    label(T, pt(P, "E", i), "E", 4, -14, C.text);
    ctx.restore();
    var t = scene.t[i], u = P.u[i], u0 = DATA.u0;
    var sat = Math.abs(u) >= (1 - 1e-9) * u0;
    var ended = t > P.t_end * (1 + 1e-12) + 1e-12;
    if (titled) {
      ctx.fillStyle = C.text; ctx.font = "bold 14px sans-serif"; ctx.textBaseline = "top";
      ctx.textAlign = "center"; ctx.fillText(P.title, vx + vw / 2, 34); ctx.textAlign = "left";
    }
    if (ended && P.note) {
      ctx.fillStyle = DATA.saturated_color; ctx.font = "bold 14px sans-serif";
      ctx.textAlign = "center"; ctx.textBaseline = "middle";
      ctx.fillText(P.note, vx + vw / 2, 62); ctx.textAlign = "left";
    }
    // voltage bar, drawn on the canvas so a screenshot carries it
    var bw = vw * 0.5, bx = vx + (vw - bw) / 2, by = canvas.height - 28, bh = 14;
    var frac = Math.max(-1, Math.min(1, u / u0));
    ctx.strokeStyle = "#999999"; ctx.lineWidth = 1; ctx.strokeRect(bx, by, bw, bh);
    ctx.fillStyle = sat ? DATA.saturated_color : "#2b7bba";
    var x0 = bx + bw / 2, x1 = x0 + frac * bw / 2;
    ctx.fillRect(Math.min(x0, x1), by, Math.abs(x1 - x0), bh);
    ctx.strokeStyle = "#333333";
    ctx.beginPath(); ctx.moveTo(x0, by); ctx.lineTo(x0, by + bh); ctx.stroke();
    ctx.fillStyle = sat ? DATA.saturated_color : C.text; ctx.font = "12px monospace";
    ctx.textBaseline = "middle";
    ctx.fillText(uText(u, sat), bx + bw + 8, by + bh / 2);
    ctx.fillStyle = C.text; ctx.fillText("u/u0", bx - 38, by + bh / 2);
    return { title: P.title, t: t, u: u, alpha: P.alpha[i], beta: P.beta[i], phi: P.phi[i],
             saturated: sat, ended: ended };
  }

  function draw() {
    var i = frame, n = scene.panels.length, vw = canvas.width / n;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
    var states = [];
    for (var k = 0; k < n; k++) { states.push(drawPanel(scene.panels[k], i, k * vw, vw, n > 1)); }
    ctx.strokeStyle = "#cccccc"; ctx.lineWidth = 1;
    for (k = 1; k < n; k++) {
      ctx.beginPath(); ctx.moveTo(k * vw, 0); ctx.lineTo(k * vw, canvas.height); ctx.stroke();
    }
    var t = scene.t[i], tTxt = "t = " + t.toFixed(3) + " s";
    ctx.fillStyle = C.text; ctx.font = "16px monospace"; ctx.textBaseline = "top";
    ctx.fillText(tTxt, 10, 10);
    ctx.font = "12px sans-serif"; ctx.fillStyle = "#666666"; ctx.textAlign = "right";
    ctx.fillText(speed + "x", canvas.width - 10, 12);
    if (scene.exaggeration !== 1) {
      ctx.fillStyle = DATA.exaggeration_color; ctx.font = "bold 13px sans-serif";
      ctx.fillText("angles drawn x" + scene.exaggeration, canvas.width - 10, 30);
    }
    ctx.textAlign = "left";
    clock.textContent = tTxt;
    var s0 = states[0];
    vtext.textContent = "u = " + uText(s0.u, s0.saturated) +
      (n > 1 ? " (" + scene.panels[0].title + ")" : "");
    vtext.className = s0.saturated ? "saturated" : "";
    scrub.value = String(i);
    current = { frame: i, t: t, u: s0.u, alpha: s0.alpha, beta: s0.beta, phi: s0.phi,
                saturated: s0.saturated, trajectory: scene.name, panels: states };
    drawnFrames += 1;
  }

  function setFrame(i) {
    frame = Math.max(0, Math.min(scene.n - 1, i | 0));
    draw();
  }

  function tick(ts) {
    if (!playing) { return; }
    if (lastTs === null) { lastTs = ts; }
    simTime += (ts - lastTs) / 1000 * speed;
    lastTs = ts;
    var f = Math.floor((simTime - scene.t0) * scene.fps + 1e-9);
    if (f >= scene.n - 1) { setFrame(scene.n - 1); pause(); return; }
    if (f !== frame) { setFrame(f); }
    window.requestAnimationFrame(tick);
  }

  function play() {
    if (playing) { return; }
    if (frame >= scene.n - 1) { setFrame(0); }
    simTime = scene.t[frame]; lastTs = null; playing = true;
    playBtn.textContent = "Pause"; playBtn.setAttribute("aria-pressed", "true");
    window.requestAnimationFrame(tick);
  }

  function pause() {
    playing = false;
    playBtn.textContent = "Play"; playBtn.setAttribute("aria-pressed", "false");
  }

  function select(name) {
    if (!(name in DATA.scenes)) { throw new Error("no trajectory " + name); }
    pause();
    scene = DATA.scenes[name];
    trajSel.value = name;
    scrub.max = String(scene.n - 1);
    exag.textContent = scene.exaggeration !== 1 ? "angles drawn x" + scene.exaggeration : "";
    caption.textContent = scene.caption || "";
    frame = 0;
    draw();
  }

  playBtn.addEventListener("click", function () { if (playing) { pause(); } else { play(); } });
  scrub.addEventListener("input", function () {
    setFrame(parseInt(scrub.value, 10));
    simTime = scene.t[frame]; lastTs = null;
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
  var links = document.querySelectorAll(".show-scene");
  for (var j = 0; j < links.length; j++) {
    links[j].addEventListener("click", function (e) {
      select(e.currentTarget.getAttribute("data-scene"));
      document.getElementById("player").scrollIntoView();
    });
  }

  window.equilibristPlayer = {
    get frame() { return frame; },
    get nFrames() { return scene.n; },
    get drawnFrames() { return drawnFrames; },
    get playing() { return playing; },
    get speed() { return speed; },
    get trajectory() { return scene.name; },
    get exaggeration() { return scene.exaggeration; },
    names: Object.keys(DATA.scenes),
    state: function () { return Object.assign({}, current); },
    play: play, pause: pause, select: select, setFrame: setFrame
  };
  speed = parseFloat(speedSel.value);
  select(DATA.order[0]);
})();
"""
