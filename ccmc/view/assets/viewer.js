/* ccmc view: draws a run from the data ccmc embedded in this page.
 *
 * Every pose was computed by ccmc's own kinematics (ccmc/view/scene.py): this script only
 * places what it draws at those poses. Units: mm and rad. Text from the run (names, messages)
 * is only ever set as text (textContent), never as markup.
 */
(function () {
  "use strict";

  var view = (window.ccmcView = { ready: false, webgl: false, errors: [], timing: { start: performance.now() } });
  function $(id) { return document.getElementById(id); }
  function el(tag, text, cls) {
    var e = document.createElement(tag);
    if (text !== undefined && text !== null) e.textContent = String(text);
    if (cls) e.className = cls;
    return e;
  }
  function decode(text, Type) {
    var bin = atob(text || "");
    var bytes = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }
  function fmt(v, digits) {
    if (v === null || v === undefined) return "none";
    if (!isFinite(v)) return String(v);
    if (Math.abs(v) >= 1e5) return v.toExponential(3);
    var text = v.toFixed(digits === undefined ? 4 : digits);
    return /^-0\.?0*$/.test(text) ? text.slice(1) : text;  // no "-0.0000"
  }
  function short(v) { return v === null ? "none" : String(Number(v.toPrecision(4))); }

  var D = JSON.parse($("ccmc-scene").textContent);
  var STATES = D.states, STEPS = D.steps, SLOTS = D.slots, N = D.joints.length;
  var poses = decode(D.poses, Float32Array);
  var qs = decode(D.q, Float64Array);
  var commanded = decode(D.commanded, Float32Array);
  var achieved = decode(D.achieved, Float32Array);
  var viewLength = decode(D.view_length, Float32Array);
  var R = D.radius;
  var step = 0;

  var COLORS = {
    revolute: 0xe8832a, prismatic: 0x2f6fdf, locked: 0x8a8a8a, passive: 0x9b59b6,
    link: 0x9aa3ab, keepIn: 0x2ca02c, keepOut: 0xd62728, port: 0x008b8b, shaft: 0x34495e,
    commanded: 0x555555, achieved: 0x1a9850, gaze: 0xf5b400, view: 0x1f9bd1,
    part: 0xa0522d, partAtMargin: 0xe6007e
  };
  function css(c) { return "#" + ("000000" + c.toString(16)).slice(-6); }

  // -- the page around the 3-D view --------------------------------------------------------
  document.title = D.title + " - ccmc view";
  $("ccmc-title").textContent = D.title;
  D.info.forEach(function (pair) {
    $("ccmc-info").appendChild(el("dt", pair[0]));
    $("ccmc-info").appendChild(el("dd", pair[1]));
  });
  $("ccmc-units").textContent = "units: mm, rad  \u00b7  grid squares: " + short(D.grid) + " mm";
  D.notes.forEach(function (note) { $("ccmc-notes").appendChild(el("li", note)); });
  var slider = $("ccmc-slider");
  slider.max = String(STEPS);

  var legend = [
    [COLORS.revolute, "revolute joint (cylinder on its axis)"],
    [COLORS.prismatic, "prismatic joint (box along its axis)"],
    [COLORS.locked, "locked joint (outlined)"],
    [COLORS.passive, "passive joint (see-through)"],
    [COLORS.link, "link between joint frames"],
    [0xd62728, "frame x axis"], [0x2ca02c, "frame y axis"], [0x1f5fd6, "frame z axis"],
    [COLORS.commanded, "commanded path (dashed)"],
    [COLORS.achieved, "achieved path"],
    [COLORS.view, "camera view direction (to the gaze point)"],
    [COLORS.gaze, "gaze point"],
    [COLORS.port, "port (remote centre of motion)"],
    [COLORS.shaft, "instrument shaft"],
    [COLORS.keepIn, "keep-in region (wireframe)"],
    [COLORS.keepOut, "keep-out region (solid, see-through)"]
  ];
  if (D.parts.length) {
    legend.push([COLORS.part, "robot part an envelope keeps in or out (point, ball, segment, capsule)"]);
    legend.push([COLORS.partAtMargin, "part at its envelope's margin this step"]);
  }
  legend.forEach(function (item) {
    var li = el("li");
    var sw = el("span", null, "ccmc-swatch");
    sw.style.background = css(item[0]);
    li.appendChild(sw);
    li.appendChild(document.createTextNode(item[1]));
    $("ccmc-legend").appendChild(li);
  });

  // joint table; each joint's colour is its line's in the plot
  var palette = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
  var rows = D.joints.map(function (j) {
    var tr = el("tr");
    var flags = [j.type === "prismatic" ? "P" : "R"];
    if (j.locked) flags.push("locked \u00b1" + short(j.lock));
    if (j.passive) flags.push("passive");
    var name = el("td");
    var sw = el("span", null, "ccmc-swatch");
    sw.style.background = palette[D.joints.indexOf(j) % palette.length];
    name.appendChild(sw);
    name.appendChild(document.createTextNode(j.name + " "));
    name.appendChild(el("span", flags.join(", "), "ccmc-flag"));
    name.title = j.type + (j.locked ? ", locked to \u00b1" + short(j.lock) + " " + j.unit + " a step" : "") + (j.passive ? ", passive" : "");
    var value = el("td", "", "ccmc-num");
    tr.appendChild(name);
    tr.appendChild(value);
    tr.appendChild(el("td", short(j.lower) + " \u2026 " + short(j.upper) + " " + j.unit, "ccmc-limits"));
    $("ccmc-joints").tBodies[0].appendChild(tr);
    return { tr: tr, value: value };
  });

  // -- 3-D scene ------------------------------------------------------------------------------
  var canvas = $("ccmc-canvas");
  var renderer = null;
  try {
    renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: true, preserveDrawingBuffer: true });
    view.webgl = true;
  } catch (err) {
    renderer = null;
    var box = $("ccmc-nogl");
    box.hidden = false;
    box.textContent = "This browser could not start WebGL, so the 3-D view is off; the step controls, " +
      "the status and the joint values still work. (" + (err && err.message ? err.message : err) + ")";
  }
  var scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf6f6f3);
  var camera = new THREE.PerspectiveCamera(40, 1, R / 1000, R * 200);
  camera.up.set(0, 0, 1);
  scene.add(camera);
  scene.add(new THREE.AmbientLight(0xffffff, 1.2));
  var head = new THREE.DirectionalLight(0xffffff, 1.8);
  head.position.set(0.3, 0.5, 1);
  camera.add(head);
  var controls = renderer ? new THREE.OrbitControls(camera, canvas) : null;
  var center = new THREE.Vector3().fromArray(D.center);

  var layers = {};
  function layer(name, label, on) {
    var g = new THREE.Group();
    g.visible = on;
    scene.add(g);
    layers[name] = g;
    var lab = el("label");
    var box = el("input");
    box.type = "checkbox";
    box.checked = on;
    box.addEventListener("change", function () { g.visible = box.checked; render(); });
    lab.appendChild(box);
    lab.appendChild(document.createTextNode(" " + label));
    $("ccmc-layers").appendChild(lab);
    return g;
  }
  var robotLayer = layer("robot", "robot", true);
  var frameLayer = layer("frames", "frames", true);
  var pathLayer = layer("paths", "paths", true);
  var portLayer = layer("ports", "port and shaft", true);
  var regionLayer = layer("regions", "regions", true);
  var partLayer = D.parts.length ? layer("parts", "envelope parts", true) : null;
  var labelLayer = layer("labels", "labels", true);
  var gridLayer = layer("grid", "grid", true);

  var sizes = { link: R * 0.010, joint: R * 0.028, triad: R * 0.10, label: R * 0.045 };
  var Y = new THREE.Vector3(0, 1, 0);

  function slotMatrix(k, s, m) {
    var o = (k * SLOTS + s) * 12;
    m.set(poses[o], poses[o + 1], poses[o + 2], poses[o + 3],
      poses[o + 4], poses[o + 5], poses[o + 6], poses[o + 7],
      poses[o + 8], poses[o + 9], poses[o + 10], poses[o + 11],
      0, 0, 0, 1);
    return m;
  }
  function slotPoint(k, s, v) {
    if (s < 0) return v.set(0, 0, 0);
    var o = (k * SLOTS + s) * 12;
    return v.set(poses[o + 3], poses[o + 7], poses[o + 11]);
  }
  // every see-through surface shares one material kind (one shader program to compile)
  function seeThrough(color, opacity) {
    return new THREE.MeshBasicMaterial({ color: color, transparent: true, opacity: opacity, side: THREE.DoubleSide, depthWrite: false });
  }
  // every lit surface shares one material kind too: all "transparent" (an opaque one at opacity 1,
  // writing depth), since three.js compiles an opaque and a transparent variant apart
  function lit(color, opacity) {
    var see = opacity !== undefined && opacity < 1;
    return new THREE.MeshLambertMaterial({ color: color, transparent: true, opacity: see ? opacity : 1, depthWrite: !see });
  }
  function placed(obj) { obj.matrixAutoUpdate = false; return obj; }
  function place(obj, k, s) { slotMatrix(k, s, obj.matrix); obj.matrixWorldNeedsUpdate = true; }

  var unitCylinder = new THREE.CylinderGeometry(1, 1, 1, 16);
  var tmpA = new THREE.Vector3(), tmpB = new THREE.Vector3(), tmpD = new THREE.Vector3();
  function rod(parent, color, radius) {
    var m = new THREE.Mesh(unitCylinder, lit(color));
    m.userData.radius = radius;
    parent.add(m);
    return m;
  }
  function stretch(m, a, b) {
    tmpD.subVectors(b, a);
    var len = tmpD.length();
    if (!(len > R * 1e-6)) { m.visible = false; return; }
    m.visible = true;
    m.position.addVectors(a, b).multiplyScalar(0.5);
    m.quaternion.setFromUnitVectors(Y, tmpD.divideScalar(len));
    m.scale.set(m.userData.radius, len, m.userData.radius);
  }

  // labels are text over the canvas, placed where their point projects (no texture to upload)
  var labelBox = $("ccmc-labels");
  var labels = [];
  var tmpL = new THREE.Vector3();
  function label(text, color, group) {
    var e = el("div", text, "ccmc-label");
    e.style.color = color || "#222";
    labelBox.appendChild(e);
    var item = { el: e, position: new THREE.Vector3(), group: group };
    labels.push(item);
    return item;
  }
  function placeLabels() {
    var w = canvas.clientWidth, h = canvas.clientHeight, on = labelLayer.visible;
    labels.forEach(function (l) {
      var show = on && l.group.visible;
      if (show) {
        tmpL.copy(l.position).project(camera);
        show = tmpL.z > -1 && tmpL.z < 1 && Math.abs(tmpL.x) <= 1 && Math.abs(tmpL.y) <= 1;
      }
      l.el.style.display = show ? "" : "none";
      if (show) l.el.style.transform = "translate(" + (((tmpL.x + 1) / 2) * w + 4).toFixed(1) + "px," + (((1 - tmpL.y) / 2) * h - 14).toFixed(1) + "px)";
    });
  }
  // dashes cut from a polyline (points: x, y, z, ...), for line segments of the one line material
  function dashes(points, dash, gap) {
    var out = [], a = new THREE.Vector3(), b = new THREE.Vector3(), d = new THREE.Vector3();
    var phase = 0;  // where in the dash + gap period the next point falls
    for (var i = 0; i + 5 < points.length; i += 3) {
      a.fromArray(points, i);
      b.fromArray(points, i + 3);
      var len = a.distanceTo(b), t = 0;
      if (!(len > 0)) continue;
      d.subVectors(b, a).divideScalar(len);
      while (t < len) {
        var inDash = phase < dash, left = inDash ? dash - phase : dash + gap - phase, run = Math.min(left, len - t);
        if (inDash) out.push(a.x + d.x * t, a.y + d.y * t, a.z + d.z * t, a.x + d.x * (t + run), a.y + d.y * (t + run), a.z + d.z * (t + run));
        t += run;
        phase = (phase + run) % (dash + gap);
      }
    }
    var g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(out), 3));
    return g;
  }

  // the robot: links between consecutive joint frames, and a marker per joint
  var links = [];
  var chainPoints = [-1];
  D.joints.forEach(function (j) { chainPoints.push(j.before, j.after); });
  for (var i = 0; i + 1 < chainPoints.length; i++) {
    var travel = i % 2 === 1;  // before -> after of one joint: a prismatic joint's travel
    var jt = D.joints[(i - 1) >> 1];
    links.push({
      a: chainPoints[i], b: chainPoints[i + 1],
      mesh: rod(robotLayer, travel && jt ? jointColor(jt) : COLORS.link, travel ? sizes.link * 0.6 : sizes.link)
    });
  }
  function jointColor(j) {
    return j.locked ? COLORS.locked : j.passive ? COLORS.passive : j.type === "prismatic" ? COLORS.prismatic : COLORS.revolute;
  }
  var markers = D.joints.map(function (j) {
    var r = sizes.joint;
    var geom = j.type === "prismatic" ? new THREE.BoxGeometry(0.9 * r, 2.6 * r, 0.9 * r) : new THREE.CylinderGeometry(r, r, 1.1 * r, 28);
    if (j.axis === "x") geom.rotateZ(-Math.PI / 2);
    if (j.axis === "z") geom.rotateX(Math.PI / 2);
    var mat = lit(jointColor(j), j.passive ? 0.45 : 1);
    var g = placed(new THREE.Group());
    g.add(new THREE.Mesh(geom, mat));
    if (j.locked || j.passive) {
      g.add(new THREE.LineSegments(new THREE.EdgesGeometry(geom), new THREE.LineBasicMaterial({ color: j.locked ? 0x111111 : COLORS.passive })));
    }
    robotLayer.add(g);
    var text = j.name + (j.locked ? " (locked)" : j.passive ? " (passive)" : "");
    return { group: g, slot: j.after, label: label(text, "#444", robotLayer) };
  });
  label("base", "#444", frameLayer).position.set(0, 0, -sizes.label);

  // named frames: axis triads, a line from where each is mounted
  var axisMats = [0xd62728, 0x2ca02c, 0x1f5fd6].map(function (c) { return lit(c); });
  var arrowHead = new THREE.ConeGeometry(2.2, 4, 12);
  arrowHead.translate(0, 2, 0);
  function triad(length) {
    var g = placed(new THREE.Group());
    var r = length * 0.035;
    [[-Math.PI / 2, "z"], [0, ""], [Math.PI / 2, "x"]].forEach(function (rot, axis) {
      var shaft = new THREE.Mesh(unitCylinder, axisMats[axis]);
      shaft.scale.set(r, length, r);
      shaft.position.y = length / 2;
      var tip = new THREE.Mesh(arrowHead, axisMats[axis]);
      tip.scale.set(r, r, r);
      tip.position.y = length;
      var arm = new THREE.Group();
      arm.add(shaft, tip);
      if (rot[1] === "z") arm.rotation.z = rot[0];
      if (rot[1] === "x") arm.rotation.x = rot[0];
      g.add(arm);
    });
    return g;
  }
  var baseTriad = triad(sizes.triad * 0.8);
  baseTriad.matrixAutoUpdate = true;
  frameLayer.add(baseTriad);
  var frames = D.frames.map(function (f) {
    var t = triad(sizes.triad);
    frameLayer.add(t);
    var geom = new THREE.BufferGeometry();
    geom.setAttribute("position", new THREE.BufferAttribute(new Float32Array(6), 3));
    var line = new THREE.Line(geom, new THREE.LineBasicMaterial({ color: 0x9a9a9a }));
    frameLayer.add(line);
    return { f: f, triad: t, line: line, label: label(f.name + (f.command ? " (command)" : ""), f.command ? "#1a6b30" : "#333", frameLayer) };
  });

  // the camera's view cone and the gaze point
  var cone = null, gazeMark = null;
  if (D.camera !== null) {
    var tx = Math.tan(20 * Math.PI / 180), ty = Math.tan(15 * Math.PI / 180);
    var v = new Float32Array([0, 0, 0, tx, ty, 1, -tx, ty, 1, -tx, -ty, 1, tx, -ty, 1]);
    var cg = new THREE.BufferGeometry();
    cg.setAttribute("position", new THREE.BufferAttribute(v, 3));
    cg.setIndex([0, 1, 2, 0, 2, 3, 0, 3, 4, 0, 4, 1, 1, 3, 2, 1, 4, 3]);
    cone = placed(new THREE.Group());
    cone.add(new THREE.Mesh(cg, seeThrough(COLORS.view, 0.18)));
    cone.add(new THREE.LineSegments(new THREE.EdgesGeometry(cg), new THREE.LineBasicMaterial({ color: COLORS.view })));
    frameLayer.add(cone);
  }
  if (D.gaze !== null) {
    gazeMark = new THREE.Mesh(new THREE.SphereGeometry(sizes.joint * 0.45, 20, 12), lit(COLORS.gaze));
    frameLayer.add(gazeMark);
  }

  // commanded and achieved paths of the command frame
  pathLayer.add(new THREE.LineSegments(dashes(commanded, R * 0.012, R * 0.008), new THREE.LineBasicMaterial({ color: COLORS.commanded })));
  var achievedGeom = new THREE.BufferGeometry();
  achievedGeom.setAttribute("position", new THREE.BufferAttribute(achieved, 3));
  pathLayer.add(new THREE.Line(achievedGeom, new THREE.LineBasicMaterial({ color: COLORS.achieved })));
  var markGeom = new THREE.SphereGeometry(sizes.joint * 0.3, 16, 10);
  var commandedMark = new THREE.Mesh(markGeom, seeThrough(COLORS.commanded, 0.9));
  commandedMark.material.wireframe = true;
  var achievedMark = new THREE.Mesh(markGeom, lit(COLORS.achieved));
  pathLayer.add(commandedMark, achievedMark);

  // ports and shafts
  var ports = D.ports.map(function (p) {
    var shafts = decode(p.shaft, Float32Array), distance = decode(p.distance, Float32Array);
    var ringR = Math.max(p.bound, sizes.joint * 0.8);
    var ring = new THREE.Mesh(new THREE.TorusGeometry(ringR, ringR * 0.12, 10, 40), lit(COLORS.port));
    ring.position.fromArray(p.position);
    var tol = new THREE.Mesh(new THREE.SphereGeometry(p.bound, 20, 12), seeThrough(COLORS.port, 0.35));
    tol.position.fromArray(p.position);
    portLayer.add(ring, tol);
    label("port " + p.name, css(COLORS.port), portLayer).position.fromArray(p.position);
    return { p: p, shafts: shafts, distance: distance, ring: ring, shaft: rod(portLayer, COLORS.shaft, sizes.link * 0.7) };
  });

  // regions: keep-in wireframe green, keep-out see-through red; a dashed shell at the margin
  function regionGeometry(r, grow) {
    var s = r.size, m = grow;
    switch (r.kind) {
      case "half-space": { var g = new THREE.PlaneGeometry(2.4 * R, 2.4 * R, 4, 4); g.translate(0, 0, m); return g; }
      case "box": return new THREE.BoxGeometry(2 * (s[0] + m), 2 * (s[1] + m), 2 * (s[2] + m));
      case "sphere": return new THREE.SphereGeometry(Math.max(s[0] + m, 1e-6), 24, 12);
      case "cylinder": {
        var c = new THREE.CylinderGeometry(Math.max(s[0] + m, 1e-6), Math.max(s[0] + m, 1e-6), Math.max(2 * (s[1] + m), 1e-6), 24, 1);
        c.rotateX(Math.PI / 2);
        return c;
      }
      case "cone": {
        var k = new THREE.ConeGeometry(s[1] * Math.tan(s[0]), s[1], 24, 1);
        k.translate(0, -s[1] / 2, 0);
        k.rotateX(-Math.PI / 2);
        return k;
      }
      default: {
        var b = new THREE.BufferGeometry();
        b.setAttribute("position", new THREE.BufferAttribute(decode(r.vertices, Float32Array), 3));
        b.setIndex(new THREE.BufferAttribute(decode(r.faces, Uint32Array), 1));
        b.computeVertexNormals();
        return b;
      }
    }
  }
  function meshFaces(r) { return r.faces ? decode(r.faces, Uint32Array).length / 3 : 0; }
  // a region whose envelope changes during the run (a step log) has its margin and on/off per state
  var regions = D.regions.map(function (r) {
    var g = placed(new THREE.Group());
    var keepIn = r.keep === "in";
    var color = keepIn ? COLORS.keepIn : COLORS.keepOut;
    var margins = r.margins ? decode(r.margins, Float32Array) : null;
    var enabledAt = r.enabled_states ? decode(r.enabled_states, Uint8Array) : null;
    // a disabled envelope's region is drawn fainter: its surfaces more see-through, its edges
    // nearer the stage's colour (not see-through: that would be one more shader program)
    var faded = [];
    function fading(mat) { faded.push({ mat: mat, opacity: mat.opacity, color: mat.color.clone() }); return mat; }
    function edgeLines(geometry, c) { return new THREE.LineSegments(geometry, fading(new THREE.LineBasicMaterial({ color: c }))); }
    var hasShape = !(r.kind === "polytope" || r.kind === "mesh") || meshFaces(r) > 0;
    var geom = hasShape ? regionGeometry(r, 0) : null;
    var curved = r.kind === "sphere" || r.kind === "cylinder" || r.kind === "cone";
    if (geom && r.kind === "mesh") {
      // a mesh is lit (its front faces, the lit material of the joints) over a faint fill,
      // so that the shape of an organ or a cavity reads; its sharp edges outlined
      g.add(new THREE.Mesh(geom, fading(seeThrough(color, keepIn ? 0.04 : 0.12))));
      g.add(new THREE.Mesh(geom, fading(lit(color, keepIn ? 0.16 : 0.5))));
      g.add(edgeLines(new THREE.EdgesGeometry(geom, 40), keepIn ? color : 0x7f1010));
    } else if (geom && keepIn) {
      g.add(new THREE.Mesh(geom, fading(seeThrough(color, 0.05))));
      g.add(edgeLines(r.kind === "half-space" ? new THREE.WireframeGeometry(geom) : new THREE.EdgesGeometry(geom, curved ? 1 : 15), color));
    } else if (geom) {
      g.add(new THREE.Mesh(geom, fading(seeThrough(color, 0.3))));
      g.add(edgeLines(new THREE.EdgesGeometry(geom, 15), 0x7f1010));
    }
    // the margin's boundary, dashed, where it has a simple shape
    var dashedShell = geom !== null && r.kind !== "cone" && r.kind !== "polytope" && r.kind !== "mesh";
    function shell(margin) {
      if (!dashedShell || !(margin > 0)) return null;
      var edges = new THREE.EdgesGeometry(regionGeometry(r, keepIn ? -margin : margin), 15).attributes.position.array;
      var cut = [];
      for (var e = 0; e + 5 < edges.length; e += 6) cut.push(dashes(edges.subarray(e, e + 6), R * 0.01, R * 0.01).attributes.position.array);
      var all = new Float32Array(cut.reduce(function (n, c) { return n + c.length; }, 0));
      cut.reduce(function (at, c) { all.set(c, at); return at + c.length; }, 0);
      var shellGeom = new THREE.BufferGeometry();
      shellGeom.setAttribute("position", new THREE.BufferAttribute(all, 3));
      var lines = new THREE.LineSegments(shellGeom, new THREE.LineBasicMaterial({ color: color }));
      g.add(lines);
      return lines;
    }
    regionLayer.add(g);
    function text(margin, enabled) {
      var notes = [];
      if (margin > 0) notes.push("margin " + fmt(margin, 2) + " mm");
      if (r.scene) notes.push("in scene frame " + r.scene);
      if (r.kind === "mesh" && !r.closed) notes.push("an open surface, the region on its back");
      if (!r.bounded && r.kind === "polytope") notes.push("unbounded, cut to the view");
      if (!enabled) notes.push("disabled");
      return r.name + " (keep " + r.keep + (notes.length ? ", " + notes.join(", ") : "") + ")";
    }
    // a mesh's label at its middle, not at its frame's origin (the base, for a file's mesh)
    var middle = new THREE.Vector3();
    if (geom && (r.kind === "mesh" || r.kind === "polytope")) { geom.computeBoundingBox(); geom.boundingBox.getCenter(middle); }
    var rg = { r: r, group: g, middle: middle, label: label(text(r.margin, r.enabled), css(keepIn ? 0x1d6e1d : 0x9c1b1b), regionLayer),
      margin: r.margin, enabled: r.enabled, shell: shell(r.margin) };
    rg.marginAt = function (k) { return margins ? margins[k] : r.margin; };
    rg.enabledAt = function (k) { return enabledAt ? enabledAt[k] === 1 : r.enabled; };
    rg.show = function (k) {  // this state's margin and on/off (a region that changes only)
      var m = rg.marginAt(k), on = rg.enabledAt(k);
      if (m !== rg.margin) {
        if (rg.shell) { g.remove(rg.shell); rg.shell.geometry.dispose(); rg.shell.material.dispose(); }
        rg.shell = shell(m);
      }
      if (m !== rg.margin || on !== rg.enabled) rg.label.el.textContent = text(m, on);
      rg.margin = m;
      rg.enabled = on;
      faded.forEach(function (f) {
        if (f.mat.isLineBasicMaterial) f.mat.color.copy(f.color).lerp(scene.background, on ? 0 : 0.6);
        else f.mat.opacity = f.opacity * (on ? 1 : 0.4);
      });
    };
    rg.show(0);
    return rg;
  });

  // the robot parts the envelopes keep in or out, in their frames' coordinates
  var parts = D.parts.map(function (p, pi) {
    var g = placed(new THREE.Group());
    var mat = lit(COLORS.part, 0.6);
    var r = p.radius, a = new THREE.Vector3().fromArray(p.points[0]);
    var dot = r > 0 ? r : sizes.joint * 0.25;
    var ball = new THREE.SphereGeometry(dot, 20, 12);
    var end = new THREE.Mesh(ball, mat);
    end.position.copy(a);
    g.add(end);
    if (p.points.length === 2) {
      var b = new THREE.Vector3().fromArray(p.points[1]);
      var far = new THREE.Mesh(ball, mat);
      far.position.copy(b);
      var body = new THREE.Mesh(unitCylinder, mat);
      body.userData.radius = r > 0 ? r : sizes.link * 0.8;
      stretch(body, a, b);
      g.add(far, body);
    }
    partLayer.add(g);
    var mine = D.envelopes.filter(function (e) { return e.part === pi; }).map(function (e) { return e.name; });
    var item = label(p.name + " (" + mine.join(", ") + ")", css(COLORS.part), partLayer);
    return { p: p, group: g, material: mat, label: item, local: a.clone() };
  });
  var envelopes = D.envelopes.map(function (e) {
    return { e: e, clearance: e.clearance ? decode(e.clearance, Float32Array) : null };
  });
  // an envelope's margin at state k: its region's, when that changes during the run
  function marginAt(ev, k) { return regions[ev.e.region].r.margins ? regions[ev.e.region].marginAt(k) : ev.e.margin; }
  function atMargin(ev, k) { return ev.clearance !== null && ev.clearance[k] <= marginAt(ev, k) + ev.e.at_margin; }

  // grid in the base xy-plane, its squares D.grid mm
  var cells = Math.max(2, Math.min(400, 2 * Math.ceil(1.3 * R / D.grid)));
  var half = (cells / 2) * D.grid;
  var gx = Math.round(center.x / D.grid) * D.grid, gy = Math.round(center.y / D.grid) * D.grid;
  var minor = [], major = [];
  for (var c = 0; c <= cells; c++) {
    var t = -half + c * D.grid, into = c === cells / 2 ? major : minor;
    into.push(gx + t, gy - half, 0, gx + t, gy + half, 0, gx - half, gy + t, 0, gx + half, gy + t, 0);
  }
  [[minor, 0xdcdcd5], [major, 0xa9a9a0]].forEach(function (part) {
    var gg = new THREE.BufferGeometry();
    gg.setAttribute("position", new THREE.BufferAttribute(new Float32Array(part[0]), 3));
    gridLayer.add(new THREE.LineSegments(gg, new THREE.LineBasicMaterial({ color: part[1] })));
  });

  // -- one state of the run ---------------------------------------------------------------
  var m4 = new THREE.Matrix4();
  function update3d(k) {
    links.forEach(function (l) { stretch(l.mesh, slotPoint(k, l.a, tmpA), slotPoint(k, l.b, tmpB)); });
    markers.forEach(function (mk) {
      place(mk.group, k, mk.slot);
      slotPoint(k, mk.slot, mk.label.position).addScalar(sizes.joint * 0.6);
    });
    frames.forEach(function (fr) {
      place(fr.triad, k, fr.f.slot);
      var pos = fr.line.geometry.attributes.position;
      slotPoint(k, fr.f.mount, tmpA);
      slotPoint(k, fr.f.slot, tmpB);
      pos.setXYZ(0, tmpA.x, tmpA.y, tmpA.z);
      pos.setXYZ(1, tmpB.x, tmpB.y, tmpB.z);
      pos.needsUpdate = true;
      fr.line.geometry.computeBoundingSphere();
      fr.label.position.copy(tmpB).addScalar(sizes.triad * 0.15);
    });
    if (cone) {
      slotMatrix(k, D.camera.slot, cone.matrix);
      var L = viewLength[k];
      cone.matrix.multiply(m4.makeScale(L, L, L));
      cone.matrixWorldNeedsUpdate = true;
    }
    if (gazeMark) slotPoint(k, D.gaze.slot, gazeMark.position);
    commandedMark.position.fromArray(commanded, 3 * k);
    achievedMark.position.fromArray(achieved, 3 * k);
    ports.forEach(function (pt) {
      var o = 6 * k;
      tmpA.set(pt.shafts[o], pt.shafts[o + 1], pt.shafts[o + 2]);
      tmpB.set(pt.shafts[o + 3], pt.shafts[o + 4], pt.shafts[o + 5]);
      stretch(pt.shaft, tmpA, tmpB);
      pt.ring.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), tmpD.subVectors(tmpB, tmpA).normalize());
    });
    regions.forEach(function (rg) {
      place(rg.group, k, rg.r.slot);
      if (rg.r.margins || rg.r.enabled_states) rg.show(k);
      rg.label.position.copy(rg.middle).applyMatrix4(rg.group.matrix);
    });
    parts.forEach(function (pt, pi) {
      place(pt.group, k, pt.p.slot);
      var touching = envelopes.some(function (ev) { return ev.e.part === pi && atMargin(ev, k); });
      pt.material.color.setHex(touching ? COLORS.partAtMargin : COLORS.part);
      pt.label.position.copy(pt.local).applyMatrix4(pt.group.matrix);
    });
  }

  function statusOf(k) { return k === 0 ? null : D.status[k - 1]; }
  function updatePanel(k) {
    var s = statusOf(k);
    var box = $("ccmc-status");
    box.textContent = k === 0 ? "start (q0), before step 1 of " + STEPS : "step " + k + " of " + STEPS + ": " + s;
    box.className = k === 0 ? "ccmc-start" : s === "ok" ? "" : "ccmc-bad";
    box.title = k === 0 ? "" : (D.meanings[s] || "");
    $("ccmc-step").textContent = k === 0 ? "start / " + STEPS : "step " + k + " / " + STEPS;
    $("ccmc-message").textContent = k === 0 ? "" : D.message[k - 1];
    var list = $("ccmc-blocking");
    list.textContent = "";
    var from = k === 0 ? 0 : D.blocking_step[k - 1];
    var rowsShown = from ? D.blocking[from - 1] : [];
    $("ccmc-blocking-head").textContent = rowsShown.length
      ? "blocking constraints" + (from !== k ? " (as diagnosed at step " + from + "; q and command unchanged since)" : "") + ":"
      : "";
    rowsShown.forEach(function (row) { list.appendChild(el("li", row)); });
    var q = qs.subarray(k * N, (k + 1) * N);
    D.joints.forEach(function (j, i) {
      rows[i].value.textContent = fmt(q[i]) + " " + j.unit;
      var at = Math.abs(q[i] - j.lower) <= 1e-6 || Math.abs(q[i] - j.upper) <= 1e-6;
      rows[i].tr.className = at ? "ccmc-at-limit" : "";
      rows[i].tr.title = at ? "at a joint limit" : "";
    });
    var pp = $("ccmc-ports");
    pp.textContent = "";
    ports.forEach(function (pt) {
      pp.appendChild(el("div", "port " + pt.p.name + ": the shaft (" + pt.p.frame + " z) passes " + fmt(pt.distance[k], 4) +
        " mm from it (bound " + fmt(pt.p.bound, 3) + " mm)"));
    });
    envelopes.forEach(function (ev) {
      var e = ev.e, part = D.parts[e.part].name, c = ev.clearance;
      var shown = c === null ? "" : isFinite(c[k]) ? " clearance " + fmt(c[k], 3) + " mm" : " (disabled)";
      var m = marginAt(ev, k);
      var text = "keep-" + e.keep + " " + e.name + ": " + part + shown + " (margin " + fmt(m, 3) + " mm)";
      var line = el("div", text, c !== null && c[k] < m - 1e-6 ? "ccmc-envelope ccmc-bad" : atMargin(ev, k) ? "ccmc-envelope ccmc-touch" : "ccmc-envelope");
      pp.appendChild(line);
    });
    drawPlot(k);
  }

  // joint values over the run, each scaled to its limits
  var plot = $("ccmc-plot"), pg = plot.getContext("2d");
  function drawPlot(k) {
    var W = plot.width, H = plot.height, strip = 8, top = 4, h = H - strip - top - 4;
    pg.clearRect(0, 0, W, H);
    pg.fillStyle = "#fff";
    pg.fillRect(0, 0, W, H);
    pg.strokeStyle = "#ddd";
    pg.strokeRect(0.5, top + 0.5, W - 1, h);
    var x = function (i) { return STATES > 1 ? (i / (STATES - 1)) * (W - 1) : 0; };
    D.joints.forEach(function (j, ji) {
      var lo = j.lower, hi = j.upper;
      if (!(hi > lo)) { lo -= 1; hi += 1; }
      pg.strokeStyle = palette[ji % palette.length];
      pg.beginPath();
      for (var i = 0; i < STATES; i++) {
        var yv = top + h - ((qs[i * N + ji] - lo) / (hi - lo)) * h;
        yv = Math.max(top, Math.min(top + h, yv));
        if (i === 0) pg.moveTo(x(i), yv); else pg.lineTo(x(i), yv);
      }
      pg.stroke();
    });
    for (var i = 1; i < STATES; i++) {
      pg.fillStyle = D.status[i - 1] === "ok" ? "#4caf50" : "#c62828";
      pg.fillRect(x(i - 1), H - strip, Math.max(1, x(i) - x(i - 1)), strip);
    }
    pg.strokeStyle = "#000";
    pg.beginPath();
    pg.moveTo(x(k) + 0.5, 0);
    pg.lineTo(x(k) + 0.5, H);
    pg.stroke();
  }
  plot.addEventListener("click", function (ev) {
    var r = plot.getBoundingClientRect();
    setStep(Math.round(((ev.clientX - r.left) / r.width) * STEPS));
  });

  // -- rendering, camera, controls ------------------------------------------------------------
  var pending = false;
  function render() {
    if (!renderer || pending) return;
    pending = true;
    requestAnimationFrame(function () {
      pending = false;
      renderer.render(scene, camera);
      placeLabels();
      if (!view.firstFrameMs) view.firstFrameMs = view.timing.first = performance.now();
    });
  }
  function resize() {
    if (!renderer) return;
    var w = canvas.clientWidth, h = canvas.clientHeight;
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(1, h);
    camera.updateProjectionMatrix();
    render();
  }
  function aim(middle, radius) {
    var dir = new THREE.Vector3(1.0, -1.35, 0.75).normalize();
    var dist = (radius / Math.sin((camera.fov * Math.PI) / 360)) * 1.05;
    camera.position.copy(middle).addScaledVector(dir, dist);
    camera.lookAt(middle);
    if (controls) { controls.target.copy(middle); controls.update(); }
    render();
  }
  function resetCamera() { aim(center, R); }
  // the envelopes up close: the box around the bounded regions and the parts at this step
  function focusEnvelopes() {
    var lo = new THREE.Vector3(Infinity, Infinity, Infinity), hi = new THREE.Vector3(-Infinity, -Infinity, -Infinity);
    var v = new THREE.Vector3();
    var groups = regions.filter(function (rg) { return rg.r.bounded; }).map(function (rg) { return rg.group; });
    parts.forEach(function (pt) { groups.push(pt.group); });
    groups.forEach(function (g) {
      g.updateMatrixWorld(true);
      g.traverse(function (o) {
        if (!o.isMesh) return;
        var b = o.geometry.boundingBox || (o.geometry.computeBoundingBox(), o.geometry.boundingBox);
        for (var c = 0; c < 8; c++) {
          v.set(c & 1 ? b.max.x : b.min.x, c & 2 ? b.max.y : b.min.y, c & 4 ? b.max.z : b.min.z).applyMatrix4(o.matrixWorld);
          lo.min(v);
          hi.max(v);
        }
      });
    });
    if (!(lo.x <= hi.x)) return;
    aim(lo.clone().add(hi).multiplyScalar(0.5), Math.max(lo.distanceTo(hi) / 2, R * 0.02));
  }
  if (D.parts.length || D.regions.some(function (r) { return r.bounded; })) {
    $("ccmc-focus").hidden = false;
    $("ccmc-focus").addEventListener("click", focusEnvelopes);
  }
  if (controls) controls.addEventListener("change", render);
  window.addEventListener("resize", resize);

  function setStep(k) {
    k = Math.max(0, Math.min(STEPS, Math.round(Number(k)) || 0));
    step = k;
    slider.value = String(k);
    update3d(k);
    updatePanel(k);
    render();
  }

  // playback: 10 steps a second at 1x
  var playing = false, last = 0, acc = 0;
  function setPlaying(on) {
    playing = on;
    $("ccmc-play").textContent = on ? "\u275a\u275a pause" : "\u25b6 play";
    if (on) {
      if (step >= STEPS) setStep(0);
      last = performance.now();
      acc = 0;
      requestAnimationFrame(tick);
    }
  }
  function tick(now) {
    if (!playing) return;
    acc += ((now - last) / 1000) * 10 * Number($("ccmc-speed").value);
    last = now;
    if (acc >= 1) {
      var n = Math.floor(acc);
      acc -= n;
      setStep(step + n);
      if (step >= STEPS) { setPlaying(false); return; }
    }
    requestAnimationFrame(tick);
  }
  function nextStop() {
    for (var d = 1; d <= STEPS; d++) {
      var k = ((step + d - 1) % STEPS) + 1;
      if (D.status[k - 1] !== "ok" && (k === 1 || D.status[k - 2] === "ok")) { setStep(k); return; }
    }
  }
  $("ccmc-play").addEventListener("click", function () { setPlaying(!playing); });
  $("ccmc-prev").addEventListener("click", function () { setPlaying(false); setStep(step - 1); });
  $("ccmc-next").addEventListener("click", function () { setPlaying(false); setStep(step + 1); });
  $("ccmc-stop").addEventListener("click", function () { setPlaying(false); nextStop(); });
  $("ccmc-reset").addEventListener("click", resetCamera);
  slider.addEventListener("input", function () { setPlaying(false); setStep(slider.value); });
  document.addEventListener("keydown", function (ev) {
    var t = ev.target && ev.target.tagName;
    if (t === "INPUT" || t === "SELECT" || t === "BUTTON" || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    if (ev.key === " ") { setPlaying(!playing); ev.preventDefault(); }
    else if (ev.key === "ArrowRight") setStep(step + 1);
    else if (ev.key === "ArrowLeft") setStep(step - 1);
    else if (ev.key === "Home") setStep(0);
    else if (ev.key === "End") setStep(STEPS);
    else if (ev.key === "n") nextStop();
    else if (ev.key === "r") resetCamera();
    else if (ev.key === "e" && !$("ccmc-focus").hidden) focusEnvelopes();
  });

  // where the robot is on the screen (CSS pixels of the canvas): for tests and screenshots
  view.robotBox = function () {
    var r = canvas.getBoundingClientRect();
    var lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    camera.updateMatrixWorld();
    for (var s = -1; s < 2 * N; s++) {
      slotPoint(step, s, tmpA).project(camera);
      var px = r.left + ((tmpA.x + 1) / 2) * r.width, py = r.top + ((1 - tmpA.y) / 2) * r.height;
      lo = [Math.min(lo[0], px), Math.min(lo[1], py)];
      hi = [Math.max(hi[0], px), Math.max(hi[1], py)];
    }
    var pad = 12;
    return { x: Math.max(r.left, lo[0] - pad), y: Math.max(r.top, lo[1] - pad),
      right: Math.min(r.right, hi[0] + pad), bottom: Math.min(r.bottom, hi[1] + pad) };
  };
  // the shader programs compiled so far: each costs a software renderer a few tenths of a second
  view.programs = function () { return renderer ? renderer.info.programs.map(function (p) { return p.cacheKey.split(",")[0]; }) : []; };
  view.setStep = setStep;
  view.step = function () { return step; };
  view.steps = STEPS;

  view.timing.built = performance.now();
  var fromHash = /(?:^#|&)step=(\d+)/.exec(window.location.hash);
  resize();
  resetCamera();
  setStep(fromHash ? Number(fromHash[1]) : 0);
  requestAnimationFrame(function () { requestAnimationFrame(function () { view.ready = true; }); });
})();
