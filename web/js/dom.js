// Small DOM helpers the admin pages share.

// Append a <td> with `text` (and class `cls`) to the row `tr`; returns the cell.
export function cell(tr, text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

// Replace the rows of `tbody` with one row per item, its cells given by `cells(tr, item)`.
export function fillRows(tbody, items, cells) {
  tbody.replaceChildren();
  for (const item of items) {
    const tr = document.createElement("tr");
    cells(tr, item);
    tbody.appendChild(tr);
  }
}
