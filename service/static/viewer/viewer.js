/* The plan viewer: draws the JSON document that GET /v1/plans/{plan_id}/view embeds (service/viewer.py)
 * with plotly.js. Positions are metres from the first cell's centre, x east and y north (docs/model.md
 * "Frames and units"); a wind vector points where the air goes (docs/api.md "Conventions"). */
document.addEventListener("DOMContentLoaded", function () {
  "use strict";

  var data = JSON.parse(document.getElementById("viewer-data").textContent);
  var plan = data.plan;
  var wps = plan.waypoints;
  var classic = data.classic;

  // Viridis, as plotly.js names it: the same stops colour the legs and the colour bar.
  var VIRIDIS = [
    [0.0, "#440154"], [0.125, "#472d7b"], [0.25, "#3b528b"], [0.375, "#2c728e"], [0.5, "#21918c"],
    [0.625, "#28ae80"], [0.75, "#5ec962"], [0.875, "#addc30"], [1.0, "#fde725"]
  ];
  var CLASSIC = "#d35400";
  var WIND = "#1565c0";
  var LEG_BUCKETS = 24;
  var WIND_ARROWS = 10;
  var CONFIG = { displaylogo: false, responsive: true, displayModeBar: "hover" };

  function fmt(value, digits) {
    return value === null || value === undefined ? "n/a" : Number(value).toFixed(digits);
  }

  function hexRgb(hex) {
    return [1, 3, 5].map(function (k) { return parseInt(hex.slice(k, k + 2), 16); });
  }

  function viridis(f) {
    f = Math.min(1, Math.max(0, f));
    for (var k = 1; k < VIRIDIS.length; k++) {
      if (f <= VIRIDIS[k][0]) {
        var a = VIRIDIS[k - 1], b = VIRIDIS[k], u = (f - a[0]) / (b[0] - a[0]);
        var ca = hexRgb(a[1]), cb = hexRgb(b[1]);
        var c = ca.map(function (v, n) { return Math.round(v + u * (cb[n] - v)); });
        return "rgb(" + c.join(",") + ")";
      }
    }
    return VIRIDIS[VIRIDIS.length - 1][1];
  }

  /* The colour range of the ground speed: whole m/s around the speeds flown, at least 1 m/s wide,
   * so that a spread of a few tenths does not look like a range from slow to fast. */
  function speedRange(speeds) {
    var known = speeds.filter(function (v) { return v !== null; });
    if (!known.length) return [0, 1];
    var lo = Math.floor(Math.min.apply(null, known)), hi = Math.ceil(Math.max.apply(null, known));
    if (hi - lo < 1) hi = lo + 1;
    return [lo, hi];
  }

  function horizontalDistances(points) {
    var s = [0];
    for (var n = 1; n < points.length; n++) {
      var a = points[n - 1].position_m, b = points[n].position_m;
      s.push(s[n - 1] + Math.hypot(b[0] - a[0], b[1] - a[1]));
    }
    return s;
  }

  /* Ground under the track: the embedded profile, else (a plan on the region, no height field)
   * each waypoint's altitude less its height above the ground. */
  function ground(points, prof) {
    if (prof && prof.s_m.length) return { s: prof.s_m, z: prof.ground_m };
    var s = horizontalDistances(points);
    return {
      s: s,
      z: points.map(function (w) { return w.alt_agl_m === null || w.alt_agl_m === undefined ? null : w.position_m[2] - w.alt_agl_m; })
    };
  }

  /* The wind series the plan planned in (its `wind` with samples, docs/api.md "Plans"), or null: a
   * gridded field, or a plan stored without it, whose wind is known at its waypoints only. With a
   * shear the samples hold at their reference height, and each voxel scales them. */
  var series = plan.wind && plan.wind.samples && plan.wind.samples.length ? plan.wind : null;
  var seriesHeight = series && series.shear ? " at " + (series.shear.reference_height_m || 10) + " m above the ground" : "";

  function seriesWind(t) {
    var s = series.samples, n = 0;
    while (n + 1 < s.length && s[n + 1].t_s <= t) n++;
    if (series.interpolation !== "linear" || n + 1 >= s.length || t <= s[0].t_s) return s[n].vector_mps;
    var a = s[n], b = s[n + 1], u = (t - a.t_s) / (b.t_s - a.t_s);
    return a.vector_mps.map(function (v, k) { return v + u * (b.vector_mps[k] - v); });
  }

  /* The wind at time t: the series' (without a shear, the wind the UAV meets), else the wind met at
   * the last waypoint reached. */
  function windAt(t) {
    if (series && !series.shear) return seriesWind(t);
    var current = wps[0];
    for (var n = 0; n < wps.length && wps[n].t_s <= t; n++) current = wps[n];
    return current.wind_mps;
  }

  /* The times the series' wind changes during the flight (s). */
  function windChanges() {
    if (!series) return [];
    var end = plan.metrics.flight_time_s;
    return series.samples.map(function (x) { return x.t_s; }).filter(function (t) { return t > 0 && t < end; });
  }

  function positionAt(t) {
    for (var n = 1; n < wps.length; n++) {
      if (t <= wps[n].t_s) {
        var a = wps[n - 1], b = wps[n], span = b.t_s - a.t_s;
        var u = span > 0 ? (t - a.t_s) / span : 1;
        return a.position_m.map(function (v, k) { return v + u * (b.position_m[k] - v); });
      }
    }
    return wps[wps.length - 1].position_m;
  }

  function compass(vector) {
    return (Math.atan2(vector[0], vector[1]) * 180 / Math.PI + 360) % 360;
  }

  function lonlatText(w) {
    return w.lonlat ? "<br>lon " + w.lonlat[0].toFixed(6) + ", lat " + w.lonlat[1].toFixed(6) : "";
  }

  // ------------------------------------------------------------------------------------ header

  /* One box of the figures above the plots: its label, its value and, if given, a line under it
   * (class "classic" for the classic A*'s figure, "detail" otherwise). */
  function figure(metric, label, value, under, underClass) {
    var div = document.createElement("div");
    div.className = "figure";
    div.dataset.metric = metric;
    [["label", label], ["value", value], [underClass || "detail", under]].forEach(function (part) {
      if (part[1] === null || part[1] === undefined) return;
      var span = document.createElement("div");
      span.className = part[0];
      span.textContent = part[1];
      div.appendChild(span);
    });
    document.getElementById("figures").appendChild(div);
  }

  function header() {
    document.getElementById("title").textContent = "Plan " + plan.plan_id;
    var where = plan.terrain_id ? "terrain " + plan.terrain_id : "region " + plan.region_id;
    var parts = [where, "objective " + plan.objective, plan.search.neighborhood,
      wps.length + " waypoints"];
    if (plan.start.lonlat) {
      parts.push("start " + plan.start.lonlat.map(function (v) { return v.toFixed(5); }).join(", ") +
        ", goal " + plan.goal.lonlat.map(function (v) { return v.toFixed(5); }).join(", ") + " (lon, lat)");
    }
    document.getElementById("subtitle").textContent = parts.join(" · ");

    var m = plan.metrics, cm = classic ? classic.metrics : (plan.classic ? plan.classic.metrics : null);
    var own = plan.classic ? plan.classic.metrics : cm;
    var energyKey = m.energy_j === null ? "distance_energy_j" : "energy_j";
    var rows = [
      ["flight time", "flight_time_s", 1, "s"],
      [energyKey === "energy_j" ? "energy (power × time)" : "distance energy (Eq. 7)", energyKey, 0, "J"],
      ["track length", "length_m", 1, "m"],
      ["climb / descent", null, 0, "m"],
      ["wind cost (Eq. 8)", "wind_cost", 3, ""]
    ];
    // The battery's energy (the power curve × time + m g × climb), where the aircraft has a model.
    if (m.energy_wh !== null && m.energy_wh !== undefined) rows.splice(1, 0, ["energy drawn", "energy_wh", 1, "Wh"]);
    rows.forEach(function (row) {
      var value = row[1] ? fmt(m[row[1]], row[2]) : fmt(m.climb_m, 0) + " / " + fmt(m.descent_m, 0);
      var under = own && row[1] ? "classic A*: " + fmt(own[row[1]], row[2]) + " " + row[3] : null;
      figure(row[1] || "climb_descent", row[0], value + " " + row[3], under, "classic");
    });
    if (plan.classic) {
      var sv = plan.classic.savings_pct;
      figure("savings", "saved against the classic A*",
        "time " + fmt(sv.time, 1) + " % · energy " + fmt(sv.energy, 1) + " % · length " + fmt(sv.length, 1) + " %");
    }
    var b = plan.battery;
    if (b) {
      var hover = b.margin_hover_min === null ? "" : " (" + fmt(b.margin_hover_min, 1) + " min of hover)";
      figure("battery", "battery", b.feasible ? "fits, " + fmt(b.margin_wh, 1) + " Wh to spare" + hover
        : "does not fit, " + fmt(-b.margin_wh, 1) + " Wh short",
        fmt(b.usable_wh, 1) + " Wh usable of " + fmt(b.battery_wh, 1) + " Wh, " + fmt(b.reserve_pct, 0) + " % reserve");
    }
    var a = plan.aircraft;
    if (a) {
      var cruise = a.default_airspeed_mps;
      var choices = (plan.airspeeds || []).map(function (r) {
        var what = r.problem ? r.problem : fmt(r.flight_time_s, 1) + " s, " + fmt(r.energy_wh, 1) + " Wh" +
          (r.chosen ? " (chosen)" : ", the chosen saves " + fmt(r.saving_pct, 1) + " %");
        return fmt(r.airspeed_mps, 1) + " m/s: " + what;
      });
      figure("airspeed", choices.length ? "airspeed, the best of " + choices.length : "airspeed",
        fmt(a.airspeed_mps, 1) + " m/s" + (cruise !== null && cruise !== a.airspeed_mps ? " (cruise " + fmt(cruise, 1) + " m/s)" : ""),
        choices.length ? choices.join(" · ") : null);
    }
    var note = classic && classic.note;
    if (note) {
      var p = document.getElementById("note");
      p.textContent = note;
      p.hidden = false;
    }
  }

  // --------------------------------------------------------------------------------------- map

  function mapTraces(range) {
    var traces = [];
    var t = data.terrain;
    if (t) {
      traces.push({
        type: "heatmap", name: "hillshade", x: t.x_m, y: t.y_m, z: t.hillshade, showscale: false,
        colorscale: [[0, "#3b3b3b"], [1, "#ffffff"]], zmin: 0, zmax: 1, zsmooth: "best", hoverinfo: "skip",
        meta: { role: "hillshade" }
      });
      traces.push({
        type: "contour", name: "contours", x: t.x_m, y: t.y_m, z: t.heights_m, ncontours: 14,
        contours: { coloring: "none", showlabels: true, labelfont: { size: 9, color: "#5a4630" } },
        line: { color: "rgba(90,70,48,0.6)", width: 0.8 }, showscale: false, showlegend: false,
        hovertemplate: "x %{x:.0f} m, y %{y:.0f} m<br>ground %{z:.1f} m<extra></extra>",
        meta: { role: "contours" }
      });
    }
    if (classic) {
      traces.push({
        type: "scatter", mode: "lines", name: "classic A*",
        x: classic.waypoints.map(function (w) { return w.position_m[0]; }),
        y: classic.waypoints.map(function (w) { return w.position_m[1]; }),
        line: { color: CLASSIC, width: 3, dash: "dash" }, hoverinfo: "skip", meta: { role: "classic" }
      });
    }
    // A dark casing under the coloured legs keeps the track legible on a light hillshade.
    traces.push({
      type: "scatter", mode: "lines", name: "track", showlegend: false, hoverinfo: "skip",
      x: wps.map(function (w) { return w.position_m[0]; }), y: wps.map(function (w) { return w.position_m[1]; }),
      line: { color: "#111111", width: 8 }, meta: { role: "path" }
    });
    // The legs, one trace per colour band (plotly.js colours a 2-D line by one colour per trace).
    var bands = [];
    for (var n = 0; n + 1 < wps.length; n++) {
      var v = wps[n].ground_speed_mps;
      var f = v === null ? 0 : (v - range[0]) / (range[1] - range[0]);
      var k = Math.round(Math.min(1, Math.max(0, f)) * (LEG_BUCKETS - 1));
      bands[k] = bands[k] || { x: [], y: [] };
      bands[k].x.push(wps[n].position_m[0], wps[n + 1].position_m[0], null);
      bands[k].y.push(wps[n].position_m[1], wps[n + 1].position_m[1], null);
    }
    bands.forEach(function (band, k) {
      if (!band) return;
      traces.push({
        type: "scatter", mode: "lines", x: band.x, y: band.y, showlegend: false, hoverinfo: "skip",
        connectgaps: false, line: { color: viridis(k / (LEG_BUCKETS - 1)), width: 4.5 }, meta: { role: "leg" }
      });
    });
    var speeds = wps.map(function (w, n) {
      return w.ground_speed_mps !== null ? w.ground_speed_mps : (n > 0 ? wps[n - 1].ground_speed_mps : null);
    });
    traces.push({
      type: "scatter", mode: "markers", name: "waypoints",
      x: wps.map(function (w) { return w.position_m[0]; }), y: wps.map(function (w) { return w.position_m[1]; }),
      marker: {
        size: 7, color: speeds, colorscale: VIRIDIS, cmin: range[0], cmax: range[1],
        line: { color: "#111111", width: 1 },
        colorbar: { title: { text: "ground speed, m/s" }, thickness: 14, len: 0.8 }
      },
      text: wps.map(function (w) {
        return "t " + w.t_s.toFixed(1) + " s<br>ground speed " + fmt(w.ground_speed_mps, 2) + " m/s<br>" +
          "altitude " + w.position_m[2].toFixed(0) + " m" +
          (w.alt_agl_m === null || w.alt_agl_m === undefined ? "" : " (" + w.alt_agl_m.toFixed(0) + " m above ground)") +
          "<br>wind [" + w.wind_mps.map(function (c) { return c.toFixed(2); }).join(", ") + "] m/s" + lonlatText(w);
      }),
      hovertemplate: "%{text}<extra></extra>", meta: { role: "waypoints" }
    });
    traces.push({
      type: "scatter", mode: "markers+text", name: "start and goal", showlegend: false, hoverinfo: "skip",
      x: [wps[0].position_m[0], wps[wps.length - 1].position_m[0]],
      y: [wps[0].position_m[1], wps[wps.length - 1].position_m[1]],
      text: ["start", "goal"], textposition: "top center", textfont: { color: "#111111" },
      marker: { size: [12, 16], symbol: ["circle", "star"], color: "#ffffff", line: { color: "#111111", width: 1.5 } },
      meta: { role: "ends" }
    });
    traces.push({
      type: "scatter", mode: "lines", name: "wind (where the air goes)", x: [null], y: [null],
      line: { color: WIND, width: 2 }, hoverinfo: "skip", meta: { role: "wind-legend" }
    });
    traces.push({
      type: "scatter", mode: "markers", name: "UAV at t", x: [wps[0].position_m[0]], y: [wps[0].position_m[1]],
      marker: { size: 14, color: "#e53935", line: { color: "#ffffff", width: 2 } }, hoverinfo: "skip",
      meta: { role: "now" }
    });
    return traces;
  }

  /* Wind arrows at waypoints evenly spread over the flight: each points where the air goes, its
   * length proportional to the wind's horizontal speed (the strongest drawn a twelfth of the map). */
  function windArrows(extent) {
    var strongest = Math.max.apply(null, wps.map(function (w) { return Math.hypot(w.wind_mps[0], w.wind_mps[1]); }));
    if (!(strongest > 0)) return [];
    var scale = extent / 12 / strongest;
    var picked = [], last = -1;
    for (var a = 0; a < WIND_ARROWS; a++) {
      var t = plan.metrics.flight_time_s * a / Math.max(1, WIND_ARROWS - 1);
      var n = 0;
      while (n + 1 < wps.length && wps[n + 1].t_s <= t) n++;
      if (n !== last) picked.push(n);
      last = n;
    }
    return picked.map(function (n) {
      var w = wps[n], p = w.position_m;
      return {
        x: p[0] + w.wind_mps[0] * scale, y: p[1] + w.wind_mps[1] * scale, ax: p[0], ay: p[1],
        xref: "x", yref: "y", axref: "x", ayref: "y", text: "", showarrow: true,
        arrowhead: 2, arrowsize: 1.2, arrowwidth: 2, arrowcolor: WIND, opacity: 0.9
      };
    });
  }

  function drawMap(range) {
    var xs = wps.map(function (w) { return w.position_m[0]; }), ys = wps.map(function (w) { return w.position_m[1]; });
    var t = data.terrain;
    var extent = t
      ? Math.max(t.x_m[t.x_m.length - 1] - t.x_m[0], t.y_m[t.y_m.length - 1] - t.y_m[0], 1)
      : Math.max(Math.max.apply(null, xs) - Math.min.apply(null, xs), Math.max.apply(null, ys) - Math.min.apply(null, ys), 1);
    var layout = {
      title: { text: "track over the terrain, coloured by ground speed", font: { size: 14 }, x: 0.02, xanchor: "left" },
      margin: { l: 60, r: 10, t: 40, b: 50 },
      xaxis: { title: { text: "east of the first cell's centre, m" }, zeroline: false, constrain: "domain" },
      yaxis: { title: { text: "north, m" }, zeroline: false, scaleanchor: "x", scaleratio: 1, constrain: "domain" },
      legend: { orientation: "h", y: -0.12 },
      annotations: windArrows(extent),
      plot_bgcolor: "#eef1f4"
    };
    return Plotly.newPlot("map", mapTraces(range), layout, CONFIG);
  }

  // ----------------------------------------------------------------------------------- profile

  function drawProfile() {
    var g = ground(wps, data.profile);
    var s = horizontalDistances(wps);
    var alt = wps.map(function (w) { return w.position_m[2]; });
    var clearance = data.clearance_m;
    var traces = [
      {
        type: "scatter", mode: "lines", name: "ground", x: g.s, y: g.z, fill: "tozeroy",
        fillcolor: "rgba(140,109,70,0.45)", line: { color: "#8c6d46", width: 1.5 }, meta: { role: "ground" },
        hovertemplate: "ground %{y:.1f} m<extra></extra>"
      }
    ];
    var lows = g.z.filter(function (v) { return v !== null; });
    var highs = alt.slice();
    if (clearance !== null) {
      var cz = g.z.map(function (v) { return v === null ? null : v + clearance; });
      traces.push({
        type: "scatter", mode: "lines", name: "clearance (+" + clearance + " m)", x: g.s, y: cz,
        line: { color: "#c0392b", width: 1.5, dash: "dot" }, meta: { role: "clearance" }, hoverinfo: "skip"
      });
      highs = highs.concat(cz.filter(function (v) { return v !== null; }));
    }
    if (classic) {
      var cs = horizontalDistances(classic.waypoints);
      var calt = classic.waypoints.map(function (w) { return w.position_m[2]; });
      traces.push({
        type: "scatter", mode: "lines", name: "classic A*", x: cs, y: calt,
        line: { color: CLASSIC, width: 2.5, dash: "dash" }, meta: { role: "classic-profile" }, hoverinfo: "skip"
      });
      highs = highs.concat(calt);
    }
    traces.push({
      type: "scatter", mode: "lines+markers", name: "planned altitude", x: s, y: alt,
      line: { color: "#1f4e9c", width: 2.5 }, marker: { size: 5 }, meta: { role: "profile" },
      hovertemplate: "%{y:.0f} m above the datum<extra></extra>"
    });
    traces.push({
      type: "scatter", mode: "markers", name: "UAV at t", x: [0], y: [alt[0]], showlegend: false,
      marker: { size: 12, color: "#e53935", line: { color: "#ffffff", width: 2 } }, hoverinfo: "skip",
      meta: { role: "now" }
    });
    // The y axis spans what is drawn (ground to the highest line), not the datum up: no empty half.
    var lo = Math.min.apply(null, lows.length ? lows : alt), hi = Math.max.apply(null, highs);
    var pad = Math.max(5, 0.08 * (hi - lo));
    var layout = {
      title: { text: "altitude profile over the ground", font: { size: 14 }, x: 0.02, xanchor: "left" },
      margin: { l: 60, r: 10, t: 40, b: 45 },
      xaxis: { title: { text: "horizontal distance along the track, m" }, range: [0, s[s.length - 1]] },
      yaxis: { title: { text: "altitude above the datum, m" }, range: [lo - pad, hi + pad] },
      legend: { orientation: "h", y: -0.25 }
    };
    return Plotly.newPlot("profile", traces, layout, CONFIG);
  }

  // -------------------------------------------------------------------------------------- wind

  function drawWind() {
    var tWp = wps.map(function (w) { return w.t_s; });
    // The wind: the series' at its own times (a change shows when it happens), else the waypoints'.
    var tWind = tWp, winds = wps.map(function (w) { return w.wind_mps; }), shape = "hv";
    if (series) {
      tWind = [0].concat(windChanges(), [plan.metrics.flight_time_s]);
      winds = tWind.map(seriesWind);
      shape = series.interpolation === "linear" ? "linear" : "hv";
    }
    function trace(name, t, values, colour, dash, lineShape) {
      return {
        type: "scatter", mode: "lines+markers", name: name, x: t, y: values, marker: { size: 4, color: colour },
        line: { shape: lineShape, color: colour, width: 2, dash: dash }, meta: { role: "wind" }
      };
    }
    var traces = [
      trace("wind speed (horizontal)" + seriesHeight, tWind, winds.map(function (w) { return Math.hypot(w[0], w[1]); }), WIND, "solid", shape),
      trace("wind east", tWind, winds.map(function (w) { return w[0]; }), "#7cb342", "dot", shape),
      trace("wind north", tWind, winds.map(function (w) { return w[1]; }), "#8e24aa", "dot", shape),
      trace("wind up", tWind, winds.map(function (w) { return w[2]; }), "#757575", "dot", shape),
      trace("ground speed", tWp, wps.map(function (w, n) { return w.ground_speed_mps !== null ? w.ground_speed_mps : (n ? wps[n - 1].ground_speed_mps : null); }), "#21918c", "solid", "hv")
    ];
    var layout = {
      // Without the plan's series the wind is known at the waypoints only (each at its arrival time):
      // a change between two waypoints then shows at the later one, and the title says so.
      title: {
        text: series ? "wind as planned (dashed where it changes), ground speed per leg"
          : "wind and ground speed at the waypoints (a change shows at the next one)",
        font: { size: 13 }, x: 0.02, xanchor: "left"
      },
      margin: { l: 60, r: 10, t: 40, b: 45 },
      xaxis: { title: { text: "time since departure, s" }, range: [0, plan.metrics.flight_time_s] },
      yaxis: { title: { text: "m/s" } },
      legend: { orientation: "h", y: -0.3 },
      shapes: windShapes(0)
    };
    return Plotly.newPlot("wind", traces, layout, CONFIG);
  }

  /* The wind plot's lines: one where the wind changes, and the time shown. */
  function windShapes(t) {
    return windChanges().map(function (c) {
      return { type: "line", x0: c, x1: c, yref: "paper", y0: 0, y1: 1, line: { color: "#757575", width: 1, dash: "dash" } };
    }).concat([nowLine(t)]);
  }

  function nowLine(t) {
    return { type: "line", x0: t, x1: t, yref: "paper", y0: 0, y1: 1, line: { color: "#e53935", width: 1.5 } };
  }

  // ---------------------------------------------------------------------------------- timeline

  function roleIndex(gd, role) {
    return gd.data.findIndex(function (tr) { return tr.meta && tr.meta.role === role; });
  }

  function showTime(t) {
    var p = positionAt(t), w = windAt(t);
    var s = horizontalDistances(wps), n = 1;
    while (n < wps.length - 1 && wps[n].t_s < t) n++;
    var a = wps[n - 1], b = wps[n], span = b.t_s - a.t_s, u = span > 0 ? Math.min(1, Math.max(0, (t - a.t_s) / span)) : 1;
    var map = document.getElementById("map"), prof = document.getElementById("profile");
    Plotly.restyle(map, { x: [[p[0]]], y: [[p[1]]] }, [roleIndex(map, "now")]);
    Plotly.restyle(prof, { x: [[s[n - 1] + u * (s[n] - s[n - 1])]], y: [[p[2]]] }, [roleIndex(prof, "now")]);
    Plotly.relayout("wind", { shapes: windShapes(t) });
    document.getElementById("time-now").textContent = t.toFixed(1) + " s";
    var speed = Math.hypot(w[0], w[1]);
    document.getElementById("wind-now").textContent = speed > 0
      ? "wind " + speed.toFixed(2) + " m/s toward " + compass(w).toFixed(0) + "° (from " +
        ((compass(w) + 180) % 360).toFixed(0) + "°), up " + w[2].toFixed(2) + " m/s"
      : "calm";
  }

  function timeline() {
    var input = document.getElementById("time");
    input.max = String(plan.metrics.flight_time_s);
    input.addEventListener("input", function () { showTime(Number(input.value)); });
    showTime(0);
  }

  // ------------------------------------------------------------------------------------ state

  /* What was drawn, read back from plotly.js's own full data, for a browser test to check against
   * the plan: the traces by role, and every problem the console saw. */
  function writeState() {
    var state = { rendered: true, problems: window.viewerProblems.slice(), plots: {} };
    ["map", "profile", "wind"].forEach(function (id) {
      var gd = document.getElementById(id);
      state.plots[id] = (gd._fullData || []).filter(function (tr) { return tr.type === "scatter"; }).map(function (tr) {
        return { name: tr.name, role: tr.meta && tr.meta.role, x: Array.from(tr.x || []), y: Array.from(tr.y || []) };
      });
      state.plots[id + "_svg_paths"] = gd.querySelectorAll("g.scatterlayer path.js-line").length;
    });
    document.getElementById("viewer-state").textContent = JSON.stringify(state);
    document.body.dataset.rendered = "true";
  }

  header();
  var range = speedRange(wps.map(function (w) { return w.ground_speed_mps; }));
  Promise.all([drawMap(range), drawProfile(), drawWind()]).then(function () {
    timeline();
    writeState();
    window.addEventListener("error", writeState);
  }).catch(function (err) {
    window.viewerProblems.push("render: " + err);
    writeState();
  });
});
