// logscan report: sortable tables and the review queue's filters.
// Reads only data-* attributes, option values and text; never builds HTML. The page is complete without it.
(function () {
  "use strict";
  function cellKey(cell, numeric) {
    var raw = cell.getAttribute("data-sort");
    var text = raw === null ? cell.textContent.trim() : raw;
    if (numeric) {
      var n = parseFloat(text);
      return isNaN(n) ? -Infinity : n;
    }
    return text.toLowerCase();
  }
  function sortBy(table, col, dir) {
    var head = table.tHead.rows[0].cells;
    var numeric = head[col].classList.contains("num");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = cellKey(a.cells[col], numeric), y = cellKey(b.cells[col], numeric);
      return (x < y ? -1 : x > y ? 1 : 0) * (dir === "descending" ? -1 : 1);
    });
    rows.forEach(function (r) { body.appendChild(r); });
    for (var i = 0; i < head.length; i++) head[i].removeAttribute("aria-sort");
    head[col].setAttribute("aria-sort", dir);
  }
  var tables = document.querySelectorAll("table.sortable");
  Array.prototype.forEach.call(tables, function (table) {
    var head = table.tHead.rows[0].cells;
    Array.prototype.forEach.call(head, function (th, col) {
      th.tabIndex = 0;
      var toggle = function () {
        sortBy(table, col, th.getAttribute("aria-sort") === "descending" ? "ascending" : "descending");
      };
      th.addEventListener("click", toggle);
      th.addEventListener("keydown", function (ev) { if (ev.key === "Enter") toggle(); });
    });
    var initial = table.getAttribute("data-initial-sort");
    if (initial) {
      var parts = initial.split(":");
      sortBy(table, parseInt(parts[0], 10), parts[1] === "asc" ? "ascending" : "descending");
    }
    table.setAttribute("data-sortable", "ready");
  });

  // The review queue: filter rows by detector, log and review state (?detector=&log=&state= preset them).
  var filters = document.getElementById("filters");
  var queue = document.querySelector("#queue table.intervals");
  if (filters && queue) {
    var selects = filters.querySelectorAll("select[data-filter]");
    var count = document.getElementById("filter-count");
    var params = new URLSearchParams(window.location.search);
    var names = { detectors: "detector", log: "log", state: "state" };
    var matches = function (row, kind, want) {
      if (!want) return true;
      if (kind === "detectors") {
        try { return JSON.parse(row.getAttribute("data-detectors") || "[]").indexOf(want) >= 0; }
        catch (e) { return false; }
      }
      return row.getAttribute("data-" + kind) === want;
    };
    var apply = function () {
      var rows = queue.tBodies[0].rows, shown = 0;
      var query = new URLSearchParams();
      Array.prototype.forEach.call(rows, function (row) {
        var ok = Array.prototype.every.call(selects, function (sel) {
          return matches(row, sel.getAttribute("data-filter"), sel.value);
        });
        row.hidden = !ok;
        if (ok) shown++;
      });
      Array.prototype.forEach.call(selects, function (sel) {
        if (sel.value) query.set(names[sel.getAttribute("data-filter")], sel.value);
      });
      count.textContent = shown + " of " + rows.length + " intervals shown";
      queue.setAttribute("data-shown", String(shown));
      try {
        var q = query.toString();
        window.history.replaceState(null, "", q ? "?" + q : window.location.pathname);
      } catch (e) { /* file:// in some browsers: the filter still works, the URL does not follow */ }
    };
    Array.prototype.forEach.call(selects, function (sel) {
      var want = params.get(names[sel.getAttribute("data-filter")]);
      if (want !== null) {
        var known = Array.prototype.some.call(sel.options, function (o) { return o.value === want; });
        if (known) sel.value = want;
      }
      sel.addEventListener("change", apply);
    });
    filters.hidden = false;
    apply();
    queue.setAttribute("data-filter", "ready");
  }

  document.documentElement.setAttribute("data-ok", "1");
  window.addEventListener("load", function () {
    var broken = Array.prototype.filter.call(document.images, function (img) {
      return !img.complete || img.naturalWidth === 0;
    }).length;
    document.documentElement.setAttribute("data-broken-images", String(broken));
  });
})();
