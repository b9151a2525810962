#!/usr/bin/env python3
"""api_check.py - the public API of libtm3 as its installed headers declare it.

Reads C headers and prints, one per line, every external function and variable they
declare ("name"), or with --undocumented the declarations that no comment directly
precedes ("header:line: name").  A declaration is a top-level statement outside any
brace that is not a typedef, a static definition or a _Static_assert; the comment may
sit on the lines right above it or end the declaration's own last line.  The test
install_api_symbols compares the names with the dynamic symbols of libtm3.so.
Usage: api_check.py [--undocumented] HEADER...
"""
import re
import sys


def declarations(path):
    """(line, name, documented) for each external declaration of one header."""
    text = open(path, encoding="utf-8").read()
    out, i, n, depth, line = [], 0, len(text), 0, 1
    stmt, stmt_line, last_comment_end_line = "", None, -10
    code_since_comment = True
    while i < n:
        c = text[i]
        if text.startswith("/*", i):
            j = text.index("*/", i + 2) + 2
            line += text.count("\n", i, j)
            last_comment_end_line = line
            if not stmt.strip():
                code_since_comment = False
            i = j
            continue
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            last_comment_end_line = line
            if not stmt.strip():
                code_since_comment = False
            i = j
            continue
        if c == "#" and not stmt.strip():          # a preprocessor line (with continuations)
            j = i
            while True:
                k = text.find("\n", j)
                k = n if k < 0 else k
                if text[k - 1] != "\\":
                    break
                j = k + 1
            line += text.count("\n", i, k)
            i = k
            continue
        if c == "\n":
            line += 1
            if not stmt.strip() and line - 1 > last_comment_end_line:
                code_since_comment = True          # a blank line between comment and code
        if c == "{":
            depth += 1
        elif c == "}":
            depth -= 1
        if depth == 0 and c == ";":
            s = " ".join(stmt.split())
            # a trailing comment on the statement's last line documents it too
            rest = text[i + 1:text.find("\n", i + 1)]
            documented = (not code_since_comment) or "/*" in rest or "//" in rest
            name = decl_name(s)
            if name:
                out.append((stmt_line, name, documented))
            stmt, stmt_line, code_since_comment = "", None, True
        elif depth == 0 or stmt:
            if c == "}" and depth == 0:
                stmt += c                           # end of a struct/enum body: keep going to ';'
            else:
                if not stmt.strip() and not c.isspace():
                    stmt_line = line
                stmt += c
        i += 1
    return out


def decl_name(s):
    """The declared name of one statement, or None if it declares nothing external."""
    if not s or s.startswith(("typedef", "static", "_Static_assert")) or "{" in s:
        return None
    if s.startswith("extern") or "(" not in s:
        if s.startswith("extern"):
            m = re.search(r"([A-Za-z_]\w*)\s*(\[[^\]]*\])*\s*$", s)
            return m.group(1) if m else None
        return None
    m = re.match(r"(.*?)\b([A-Za-z_]\w*)\s*\(", s)
    if not m or m.group(1).strip().endswith("(*"):
        return None
    return m.group(2)


def main(argv):
    undoc = argv[:1] == ["--undocumented"]
    for path in argv[1:] if undoc else argv:
        for line, name, documented in declarations(path):
            if undoc and not documented:
                print(f"{path}:{line}: {name}")
            elif not undoc:
                print(name)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
