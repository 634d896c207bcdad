#!/usr/bin/env python3
"""Fails when a library function is longer than the house limit (150 lines).

Usage: check_function_length.py [--max N] [--list] ROOT

Scans the C++ sources (.cpp, .h) of the library folders under ROOT (core,
lgt, raytrace, validate, calibration, experiments) with a brace-matching
scan: comments, string and character literals are blanked first; a `{` at
namespace, class or struct level whose preceding text has a parameter list
opens a function body (free functions, member functions defined in a class,
constructors with initialiser lists), and the function's length is the
lines from the first line of its declaration to its closing brace. Lambdas
and local classes count toward the function they are in. Prints each
function over the limit as `path:line: Name is N lines (limit M)` and exits
1 if there is any; --list prints every function's length instead.
"""
import argparse
import pathlib
import re
import sys

LIBRARIES = ("core", "lgt", "raytrace", "validate", "calibration", "experiments", "view", "app", "python/src")
SCOPE_WORDS = re.compile(r"\b(namespace|class|struct|union|enum)\b|\bextern\s*$")


def blank_comments_and_literals(text):
    """The text with comments and literals replaced by spaces (newlines kept)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "R" and text.startswith('R"', i) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'R"([^(\s]*)\(', text[i:])
            if not m:
                out.append(c)
                i += 1
                continue
            end = text.find(")" + m.group(1) + '"', i)
            j = n if end < 0 else end + len(m.group(1)) + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c in "\"'":
            if c == "'" and i > 0 and text[i - 1].isalnum():  # digit separator: 1'000
                out.append(" ")
                i += 1
                continue
            j = i + 1
            while j < n and text[j] != c and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            j = min(j + 1, n)
            out.append(" " * (j - i))
            i = j
        else:
            out.append(c)
            i += 1
    code = "".join(out)
    # Preprocessor lines (with their continuations) are not C++ scope.
    return re.sub(r"(?m)^[ \t]*#(?:[^\n]*\\\n)*[^\n]*", lambda m: re.sub(r"[^\n]", " ", m.group(0)), code)


def matching_brace(code, open_at):
    depth = 0
    for j in range(open_at, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code) - 1


def function_name(header):
    """The declarator's name: the identifier before its parameter list."""
    header = re.sub(r"__attribute__\s*\(\(.*?\)\)", " ", header)
    header = re.sub(r"\btemplate\s*<[^{]*?>\s*", " ", header)
    m = re.search(r"((?:[\w]+::)*~?(?:operator\s*[^\s(]+|\w+))\s*\(", header)
    return m.group(1) if m else "?"


SELF_TEST = """
#define TARGET __attribute__((target("avx2")))
#define MULTI(x) \\
  do { x; } while (0)
namespace a { namespace {
struct S {
  int x{1};
  S(int v) : x{v}, y(2) {
    auto f = [&] { return v; };
  }
  int Get() const { return x; }
  int y;
};
const int kTable[] = {1, 2, 3};
}  // namespace
__attribute__((target("avx2"))) void Kernel(const char* s = "{") {
  if (s) { return; }
  // }
}
int Long(int v) {
""" + "  v += 1;\n" * 151 + """  return v;
}
}  // namespace a
"""


def self_test():
    """The scanner on a known source: names, spans, initialisers, literals."""
    got = {name: last - first + 1 for name, first, last in functions(blank_comments_and_literals(SELF_TEST))}
    want = {"S": 3, "Get": 1, "Kernel": 4, "Long": 154}
    if got != want:
        print(f"check_function_length: self-test failed: got {got}, want {want}", file=sys.stderr)
        return False
    return True


def functions(code):
    """(name, first line, last line) of every function body in `code`."""
    found = []
    line_of = lambda pos: code.count("\n", 0, pos) + 1
    pos, header_start = 0, 0
    while pos < len(code):
        c = code[pos]
        if c in ";}":
            header_start = pos + 1
        elif c == "{":
            header = code[header_start:pos]
            flat = " ".join(header.split())
            if SCOPE_WORDS.search(flat) and "(" not in flat.split("{")[0].split("=")[0]:
                header_start = pos + 1  # a scope: functions inside it are scanned
            elif ")" in flat and not flat.rstrip().endswith("="):
                end = matching_brace(code, pos)
                after = code[end + 1 :].lstrip()[:1]
                if after in (",", "{"):  # a braced member initialiser: the body comes later
                    pos = end + 1
                    continue
                lead = len(header) - len(header.lstrip())
                found.append((function_name(flat), line_of(header_start + lead), line_of(end)))
                pos, header_start = end, end + 1
            else:  # an initialiser or other braced block at scope level
                end = matching_brace(code, pos)
                pos = end
        pos += 1
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root")
    ap.add_argument("--max", type=int, default=150)
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args()
    if not self_test():
        return 2
    root = pathlib.Path(args.root)
    over, count = [], 0
    for lib in LIBRARIES:
        for path in sorted((root / lib).rglob("*")):
            if path.suffix not in (".cpp", ".h"):
                continue
            code = blank_comments_and_literals(path.read_text(encoding="utf-8", errors="replace"))
            for name, first, last in functions(code):
                count += 1
                length = last - first + 1
                rel = path.relative_to(root)
                if args.list:
                    print(f"{length:5d} {rel}:{first}: {name}")
                if length > args.max:
                    over.append(f"{rel}:{first}: {name} is {length} lines (limit {args.max})")
    if count == 0:
        print(f"check_function_length: no functions found under {root}", file=sys.stderr)
        return 2
    for o in over:
        print(o)
    print(f"check_function_length: {count} functions, {len(over)} over {args.max} lines", file=sys.stderr)
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
