#!/usr/bin/env python3
"""mkman.py - a man page from its source docs/man/NAME.SECTION.in and the programs' --help.

The source is roff: the page's header, NAME and the sections no --help carries
(ENVIRONMENT, FILES, SEE ALSO, ...).  Two directives put a program's help in:

    .\\" @help PROG [ARG...]              SYNOPSIS and DESCRIPTION from `PROG ARG... `
    .\\" @help-sub TITLE -- PROG [ARG...]  a subsection TITLE with that help (a command)

PROG runs from --bin with argv[0] PROG; its stdout (or, if empty, stderr) is the help.
"@VERSION@" becomes --version.  The help is turned into roff by its layout: the
"usage:" lines (and lines indented 5 or more under them) are the synopsis, an
unindented line ending in ':' a heading, an indented line that starts with '-', or
has a gap of two spaces, or is followed by a deeper indented line, an entry of a
list (.TP) whose deeper lines are its text; other lines are paragraphs.  Every
character is escaped ('-' as \\-, so options are never hyphenated or broken), and
hyphenation is off: the page shows each option as --help spells it, which the test
install_man_pages checks.  Usage: mkman.py --bin DIR --version V SOURCE.in > PAGE
"""
import os
import re
import subprocess
import sys


def esc(text):
    """Roff-escape one line of help text."""
    out = []
    for ch in text:
        if ch == "\\":
            out.append("\\e")
        elif ch == "-":
            out.append("\\-")
        elif ord(ch) > 126:
            out.append("\\[u%04X]" % ord(ch))
        else:
            out.append(ch)
    s = "".join(out)
    return "\\&" + s if s[:1] in (".", "'") else s


def run_help(bindir, argv):
    """The help text of argv (argv[0] a program in bindir)."""
    path = os.path.join(bindir, argv[0])
    env = dict(os.environ)
    if argv[0] == "tm3-sweep":  # a sanitizer build: LeakSanitizer reports what MPI_Init keeps, Open MPI's own
        env["ASAN_OPTIONS"] = (env.get("ASAN_OPTIONS", "") + ":detect_leaks=0").lstrip(":")
    p = subprocess.run(argv, executable=path, capture_output=True, text=True, timeout=60, env=env)
    if p.returncode != 0:
        sys.exit(f"mkman: {' '.join(argv)} exited {p.returncode}: {p.stderr.strip()}")
    return p.stdout if p.stdout.strip() else p.stderr


def indent(line):
    return len(line) - len(line.lstrip(" "))


def convert(text, sub_title=None):
    """Roff for one help text; sub_title: as a subsection of that title, else SYNOPSIS + DESCRIPTION."""
    lines = text.rstrip("\n").split("\n")
    out, i = [], 0
    usage = []
    while i < len(lines) and (lines[i].lower().startswith("usage:") or (usage and indent(lines[i]) >= 5)):
        usage.append(re.sub(r"^usage:\s*", "", lines[i], flags=re.I) if not usage else lines[i])
        i += 1
    if usage:
        strip = min(indent(u) for u in usage[1:]) - 0 if len(usage) > 1 else 0
        strip = min(strip, 7)   # "usage: " is 7 columns; keep later lines' alignment under the first
        body = [usage[0]] + [u[strip:] for u in usage[1:]]
        if sub_title:
            out += ['.SS "%s"' % esc(sub_title)]
        else:
            out += [".SH SYNOPSIS"]
        out += [".nf"] + [esc(u) for u in body] + [".fi"]
    if not sub_title:
        out.append(".SH DESCRIPTION")
    mode = "para"          # para: filling a paragraph; item: in a .TP's text
    item_indent = desc_col = None
    started = False
    while i < len(lines):
        line = lines[i]
        nxt = next((l for l in lines[i + 1:] if l.strip()), "")
        ind = indent(line)
        s = line.strip()
        if not s:
            mode, started = "para", False
            i += 1
            continue
        if ind == 0 and s.endswith(":") and len(s) < 60:
            out += [".PP", ".B " + esc(s)] if sub_title else [".SS " + esc(s[:-1].capitalize() if s.islower() else s[:-1])]
            mode, started = "para", True
            i += 1
            continue
        is_entry = 0 < ind <= 4 and (s.startswith("-") or re.search(r"\S {2,}\S", s)
                                     or (nxt and indent(nxt) >= ind + 4))
        if mode == "item" and ind > item_indent and not is_entry:
            if desc_col is None:
                desc_col = ind
            elif ind == desc_col and re.match(r"\w+ {2,}\S", s):
                out.append(".br")      # a sub-list in the text: each of its entries on a line
            out.append(esc(s))
            i += 1
            continue
        if is_entry:
            m = re.match(r"(\S.*?)( {2,}(\S.*))?$", s)
            tag, desc = m.group(1), m.group(3)
            # a tag carried on over lines starting with '[' (a command's arguments)
            while desc is None and i + 1 < len(lines) and lines[i + 1].strip().startswith("["):
                i += 1
                m = re.match(r"(\S.*?)( {2,}(\S.*))?$", lines[i].strip())
                tag, desc = tag + " " + m.group(1), m.group(3)
            out += [".TP", "\\fB" + esc(tag) + "\\fR"]
            desc_col = None
            if desc:
                out.append(esc(desc))
                desc_col = len(lines[i]) - len(desc)
            mode, item_indent = "item", ind
            i += 1
            continue
        if mode != "para" or not started:
            out.append(".PP")
        mode, started = "para", True
        out.append(esc(s))
        i += 1
    return out


def main(argv):
    args = {"--bin": "build", "--version": ""}
    while argv and argv[0] in args:
        args[argv[0]] = argv[1]
        argv = argv[2:]
    if len(argv) != 1:
        sys.exit("usage: mkman.py --bin DIR --version V SOURCE.in > PAGE")
    src = argv[0]
    out = []
    for line in open(src, encoding="utf-8").read().split("\n"):
        m = re.match(r'\.\\" @help(-sub)? (.*)$', line)
        if not m:
            out.append(line.replace("@VERSION@", args["--version"]))
            continue
        words = m.group(2).split()
        if m.group(1):
            sep = words.index("--")
            out += convert(run_help(args["--bin"], words[sep + 1:]), " ".join(words[:sep]))
        else:
            out += convert(run_help(args["--bin"], words))
    sys.stdout.write("\n".join(out).rstrip("\n") + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
