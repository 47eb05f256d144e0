// The scene editor: a plain textarea over a backdrop that marks the offending characters and
// writes each error's message at the end of its line; a gutter of line numbers; and a list of the
// errors (click one to select its text). Errors are {pointer, message} (from problem+json) or
// {offset, message} (a JSON syntax error).

import { locate, lineOf, parse } from "./jsonmap.js";

// JSON with short arrays of numbers on one line ([0, 0, 1]), objects one key a line.
export function pretty(value, indent = "") {
  const inner = indent + "  ";
  if (Array.isArray(value)) {
    if (value.every((v) => v === null || typeof v !== "object")) return `[${value.map((v) => JSON.stringify(v)).join(", ")}]`;
    return `[\n${value.map((v) => inner + pretty(v, inner)).join(",\n")}\n${indent}]`;
  }
  if (value && typeof value === "object") {
    const keys = Object.keys(value);
    if (!keys.length) return "{}";
    return `{\n${keys.map((k) => `${inner}${JSON.stringify(k)}: ${pretty(value[k], inner)}`).join(",\n")}\n${indent}}`;
  }
  return JSON.stringify(value);
}

const html = (s) => s.replaceAll("&", "&amp;").replaceAll("<", "&lt;").replaceAll(">", "&gt;");

export class Editor {
  constructor({ source, backdrop, gutter, list, kind }) {
    Object.assign(this, { source, backdrop, gutter, list, kind });
    this.errors = [];
    this.parsed = null;
    source.addEventListener("input", () => this.refresh());
    source.addEventListener("scroll", () => this.sync());
    source.addEventListener("keydown", (e) => {
      if (e.key === "Tab") {
        e.preventDefault();
        // through the browser's editing commands, so that Ctrl+Z takes it back like typing
        if (!document.execCommand("insertText", false, "  ")) {
          source.setRangeText("  ", source.selectionStart, source.selectionEnd, "end");
        }
        this.refresh();
      }
    });
  }

  get text() { return this.source.value; }

  set text(value) {
    this.source.value = value;
    this.source.scrollTop = 0;
    this.refresh();
  }

  // Replaces the whole text as one edit that the browser's undo (Ctrl+Z) takes back: a gallery
  // click or an uploaded mesh never throws the user's edits away for good.
  replace(value) {
    const s = this.source;
    s.focus({ preventScroll: true });
    s.select();
    if (!document.execCommand("insertText", false, value) || s.value !== value) s.value = value;
    s.setSelectionRange(0, 0);
    s.scrollTop = 0;
    this.refresh();
  }

  // Parses the text; returns {request, prefix} or null (the syntax error is then shown).
  // A document with a "type" at its top is a bare scene (pointers /scene/... map into it);
  // otherwise it is a request body with a "scene" key.
  refresh() {
    try {
      const { value, spans } = parse(this.text);
      const bare = value && typeof value === "object" && !Array.isArray(value) && "type" in value;
      this.parsed = { value, spans, prefix: bare ? "/scene" : "" };
      this.kind.textContent = bare ? "scene" : "request";
      this.show([]);
    } catch (err) {
      if (err.offset === undefined) throw err;
      this.parsed = null;
      this.show([{ offset: err.offset, message: `JSON: ${err.message}` }]);
    }
    return this.parsed;
  }

  request() {
    if (!this.parsed) return null;
    const { value, prefix } = this.parsed;
    if (prefix) return { scene: value };
    return value && typeof value === "object" && !Array.isArray(value) ? { ...value } : null;
  }

  // Shows problem+json errors (pointers into the request body) or syntax errors (offsets).
  show(errors) {
    const text = this.text;
    this.errors = errors.map((e) => {
      if (e.offset !== undefined) {
        const end = Math.min(e.offset + 1, text.length);
        return { ...e, start: Math.min(e.offset, text.length), end, line: lineOf(text, e.offset) };
      }
      const prefix = this.parsed?.prefix ?? "";
      const inside = e.pointer === prefix || e.pointer.startsWith(prefix + "/");
      const local = inside ? e.pointer.slice(prefix.length) : null;
      const where = local !== null && this.parsed ? locate(this.parsed.spans, local) : null;
      if (!where) return { ...e, line: null };
      const end = where.exact ? where.end : where.start + 1; // a missing key: mark its object's brace
      return { ...e, start: where.start, end, line: lineOf(text, where.start), exact: where.exact };
    });
    this.paint();
  }

  paint() {
    const text = this.text;
    const marks = new Uint8Array(text.length + 1);
    const notes = new Map(); // line -> messages
    for (const e of this.errors) {
      if (e.start === undefined) continue;
      marks.fill(1, e.start, Math.max(e.end, e.start + 1));
      const what = e.pointer !== undefined ? `${e.pointer}: ${e.message}` : e.message;
      notes.set(e.line, [...(notes.get(e.line) || []), what]);
    }
    let out = "";
    let line = 1;
    let inMark = false;
    for (let k = 0; k <= text.length; k++) {
      const ch = text[k];
      if (marks[k] && !inMark && ch !== "\n") { out += "<mark>"; inMark = true; }
      if ((!marks[k] || ch === "\n" || ch === undefined) && inMark) { out += "</mark>"; inMark = false; }
      if (ch === "\n" || ch === undefined) {
        if (notes.has(line)) out += `<span class="note">  \u2190 ${html(notes.get(line).join("; "))}</span>`;
        if (ch === "\n") out += "\n";
        line++;
      } else {
        out += html(ch);
      }
    }
    this.backdrop.innerHTML = out + "\n";
    const bad = new Set(this.errors.map((e) => e.line));
    this.gutter.innerHTML = Array.from({ length: line - 1 }, (_, n) =>
      `<div${bad.has(n + 1) ? ' class="bad"' : ""}>${n + 1}</div>`).join("");
    this.list.replaceChildren(...this.errors.map((e) => this.item(e)));
    this.sync();
  }

  item(e) {
    const li = document.createElement("li");
    li.className = "error";
    const where = e.line ? `line ${e.line}` : "request";
    li.innerHTML = `<span class="where">${where}</span> ` +
      (e.pointer !== undefined ? `<code class="pointer">${html(e.pointer || "/")}</code> ` : "") +
      `<span class="message">${html(e.message)}</span>`;
    if (e.start !== undefined) {
      li.addEventListener("click", () => {
        this.source.focus();
        this.source.setSelectionRange(e.start, e.end);
      });
    }
    return li;
  }

  // Scrolls the first marked error into view.
  reveal() {
    const first = this.errors.find((e) => e.line);
    if (!first) return;
    const lineHeight = parseFloat(getComputedStyle(this.source).lineHeight) || 18;
    const top = (first.line - 1) * lineHeight;
    const { scrollTop, clientHeight } = this.source;
    if (top < scrollTop || top > scrollTop + clientHeight - 2 * lineHeight) {
      this.source.scrollTop = Math.max(0, top - clientHeight / 3);
    }
    this.sync();
  }

  sync() {
    this.backdrop.scrollTop = this.source.scrollTop;
    this.backdrop.scrollLeft = this.source.scrollLeft;
    this.gutter.scrollTop = this.source.scrollTop;
  }
}
