// logscan report: sortable tables. Reads only data-sort attributes and text; never builds HTML.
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
  document.documentElement.setAttribute("data-ok", "1");
  window.addEventListener("load", function () {
    var broken = Array.prototype.filter.call(document.images, function (img) {
      return !img.complete || img.naturalWidth === 0;
    }).length;
    document.documentElement.setAttribute("data-broken-images", String(broken));
  });
})();
