// JSON text -> value plus where each value sits in the text, keyed by JSON Pointer, so that the
// server's error pointers (/scene/children/1/radius) can be shown at the right characters.
// A plain recursive-descent parser (RFC 8259); errors carry the offset where parsing stopped.

export class JsonError extends Error {
  constructor(message, offset) {
    super(message);
    this.offset = offset;
  }
}

const escape = (key) => String(key).replaceAll("~", "~0").replaceAll("/", "~1");
const ESCAPES = { '"': '"', "\\": "\\", "/": "/", b: "\b", f: "\f", n: "\n", r: "\r", t: "\t" };

export function parse(text) {
  const spans = new Map(); // pointer -> {start, end, keyStart?}
  let i = 0;
  const fail = (message, at = i) => { throw new JsonError(message, at); };
  const space = () => { while (i < text.length && " \t\n\r".includes(text[i])) i++; };
  const expect = (ch) => {
    if (text[i] !== ch) fail(text[i] === undefined ? `expected '${ch}' but the text ended` : `expected '${ch}', found '${text[i]}'`);
    i++;
  };

  function string() {
    const start = i;
    expect('"');
    let out = "";
    for (;;) {
      const ch = text[i];
      if (ch === undefined) fail("unterminated string", start);
      if (ch === '"') { i++; return out; }
      if (ch < " ") fail("control character in a string (use \\n, \\t...)");
      if (ch === "\\") {
        const next = text[i + 1];
        if (next === "u") {
          const hex = text.slice(i + 2, i + 6);
          if (!/^[0-9a-fA-F]{4}$/.test(hex)) fail("bad \\u escape");
          out += String.fromCharCode(parseInt(hex, 16));
          i += 6;
        } else if (next in ESCAPES) {
          out += ESCAPES[next];
          i += 2;
        } else fail(`bad escape '\\${next ?? ""}'`);
      } else { out += ch; i++; }
    }
  }

  function number() {
    const m = /^-?(0|[1-9]\d*)(\.\d+)?([eE][+-]?\d+)?/.exec(text.slice(i, i + 400));
    if (!m) fail(`unexpected '${text[i]}'`);
    i += m[0].length;
    return Number(m[0]);
  }

  function value(pointer) {
    space();
    const start = i;
    let out;
    const ch = text[i];
    if (ch === "{") out = object(pointer);
    else if (ch === "[") out = array(pointer);
    else if (ch === '"') out = string();
    else if (ch === "t" && text.startsWith("true", i)) { out = true; i += 4; }
    else if (ch === "f" && text.startsWith("false", i)) { out = false; i += 5; }
    else if (ch === "n" && text.startsWith("null", i)) { out = null; i += 4; }
    else if (ch === "-" || (ch >= "0" && ch <= "9")) out = number();
    else if (ch === undefined) fail("a value is missing: the text ended");
    else fail(`unexpected '${ch}': expected a value`);
    const span = spans.get(pointer) || {};
    spans.set(pointer, { ...span, start, end: i });
    return out;
  }

  function object(pointer) {
    const out = {};
    expect("{");
    space();
    if (text[i] === "}") { i++; return out; }
    for (;;) {
      space();
      const keyStart = i;
      if (text[i] !== '"') fail(text[i] === undefined ? "unterminated object" : `expected a "key", found '${text[i]}'`);
      const key = string();
      const child = `${pointer}/${escape(key)}`;
      if (Object.hasOwn(out, key)) fail(`duplicate key "${key}"`, keyStart);
      spans.set(child, { keyStart });
      space();
      expect(":");
      out[key] = value(child);
      space();
      if (text[i] === ",") { i++; continue; }
      if (text[i] === "}") { i++; return out; }
      fail(text[i] === undefined ? "unterminated object: expected '}'" : `expected ',' or '}', found '${text[i]}'`);
    }
  }

  function array(pointer) {
    const out = [];
    expect("[");
    space();
    if (text[i] === "]") { i++; return out; }
    for (;;) {
      out.push(value(`${pointer}/${out.length}`));
      space();
      if (text[i] === ",") { i++; continue; }
      if (text[i] === "]") { i++; return out; }
      fail(text[i] === undefined ? "unterminated array: expected ']'" : `expected ',' or ']', found '${text[i]}'`);
    }
  }

  const result = value("");
  space();
  if (i < text.length) fail(`unexpected '${text[i]}' after the end of the document`);
  return { value: result, spans };
}

// The span for a pointer, or for its nearest ancestor that is in the text (a missing key).
export function locate(spans, pointer) {
  let p = pointer;
  for (;;) {
    const span = spans.get(p);
    if (span && span.start !== undefined) {
      const start = p === pointer && span.keyStart !== undefined ? span.keyStart : span.start;
      return { pointer: p, exact: p === pointer, start, end: span.end };
    }
    if (p === "") return null;
    p = p.slice(0, p.lastIndexOf("/"));
  }
}

export function lineOf(text, offset) {
  let line = 1;
  for (let k = 0; k < offset && k < text.length; k++) if (text[k] === "\n") line++;
  return line;
}
