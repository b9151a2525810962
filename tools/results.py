#!/usr/bin/env python3
"""tools/results.py: measures tm3rt against the paper and POV-Ray and writes
results.md, with results/tables.md (the long per-run tables), results/figures.json
(the commands behind every figure), results/runs.json and the charts beside it
(issues 6 and 16): docs/ when asked (`make results-update`), else build/results/.

It starts no runs: it reads the JSON lines `tm3 sweep` wrote for the plan
docs/results/plan.json (`tm3 render` on the emulated board with its --stats JSON,
`tm3 export-pov --render --json` for POV-Ray 3.7), looking each run up by its
point. It computes the tables and findings, writes one gnuplot script and data file
per chart (results/NAME.gp, NAME.dat) and runs gnuplot on them. The words are not
here: every sentence, heading and table head of the two documents is a block of
tools/results_template.md, filled in with string.Template. It uses only the Python
standard library. Without gnuplot it says so and leaves the charts out. `make
results` runs the sweep and then this; `make bench` does both after tm3-bench.

    build/tm3 sweep docs/results/plan.json -o build/results/runs.jsonl
    python3 tools/results.py --runs build/results/runs.jsonl --out build/results
    # --quick: the sizes of docs/results/plan-quick.json (RESULTS_QUICK=1)
"""

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import string
import struct
import subprocess
import sys
import time
import zlib

# ---- the paper's numbers (Fender & Rose 2003, Tables 1 and 2) -------------------------

SCENES = ["landscape-a", "landscape-b", "rainstorm", "sphere", "tm3-model"]
PAPER = {
    #               triangles, POV-Ray 3.1 on a 2 GHz P4 (s), prototype (s), speedup, Table 2 (s)
    "landscape-a": (51200, 6.93, 0.29, 23.0, 0.024),
    "landscape-b": (51200, 7.03, 0.40, 17.5, 0.033),
    "rainstorm":   (30848, 0.29, 0.81, 0.35, 0.068),
    "sphere":      (2048,  0.48, 0.17, 2.8,  0.014),
    "tm3-model":   (1304,  0.20, 0.13, 1.5,  0.011),
}
PAPER_NAME = {"landscape-a": "Landscape A", "landscape-b": "Landscape B",
              "rainstorm": "Rain Storm", "sphere": "Shaded Sphere", "tm3-model": "TM3 Model"}
PROTO_HZ = None            # the prototype's clock (paper §3): from `tm3 render --list-profiles`
PAPER_ENH_TESTS = 600e6    # paper §7: tests per second of the enhanced system
BACKGROUND = (0x1E, 0x24, 0x30)   # RENDER_DEFAULT_BACKGROUND: a board pixel of this colour is a miss

# ---- sizes ---------------------------------------------------------------------------

# (they must be the sizes of docs/results/plan.json and plan-quick.json; plan_res
# is the plan's "paper resolution", which the full run's fit checks)
FULL = dict(fit=[256, 384, 512], big=512, tradeoff=64, formats=128, pov_reps=3, plan_res=324)
QUICK = dict(fit=[32, 48, 64], big=96, tradeoff=32, formats=32, pov_reps=1, paper_res=64)
# the clustered bar charts' common gnuplot settings
HISTOGRAM = ("set style data histograms\nset style histogram clustered gap 1\n"
             "set style fill solid 0.8 border -1\nset boxwidth 0.9\nset grid ytics\n")
# number-format sweeps (section 5): ray direction bits and divider quotient bits;
# the defaults, 16 and 31, are the base run of each scene
DIR_BITS = [4, 6, 8, 10, 12, 14]
DIV_BITS = [16, 20, 24, 28]
# fidelity levels (section 5c): temporal decoupling windows (the link latency, 4, is exact)
QUANTA = [4, 64, 256, 1024, 4096, 16384, 65536]
# Brute force on FPGA 0 costs about pixels x triangles cycles (3-cycle reads, 3 rays per
# read). Speed/accuracy runs do it where that is small, and for landscape-a and the
# rainstorm (a large scene with a tight and one with a loose hierarchy) in fast fidelity only.
BRUTE_CYCLE_BUDGET = 16e6
BRUTE_BIG = ("landscape-a", "rainstorm")
BRUTE_BIG_BUDGET = 250e6


def log(msg):
    print(msg, flush=True)


def fmt_int(n):
    return "—" if n is None else f"{int(round(n)):,}"


def fmt(x, nd=3):
    return "—" if x is None else f"{x:.{nd}f}"


def fmt_pct(x, nd=2):
    return "—" if x is None else f"{100 * x:.{nd}f} %"


def fmt_ms(s, nd=1):
    return "—" if s is None else f"{1000 * s:.{nd}f}"


def span(values, f):
    """'lo–hi' of values in format f, or one value when both read the same."""
    lo, hi = f.format(min(values)), f.format(max(values))
    return lo if lo == hi else f"{lo}–{hi}"


def ratio(a, b):
    return None if a is None or b is None or b == 0 else a / b


# ---- PNG reading (8/16-bit, non-interlaced), for hit/miss masks -----------------------

def png_read(path):
    """Returns (width, height, channels, rows) with rows a list of bytearrays of 8-bit
    samples (16-bit samples keep their high byte)."""
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG")
    pos, idat, hdr = 8, [], None
    while pos + 8 <= len(data):
        n, typ = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if typ == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif typ == b"IDAT":
            idat.append(body)
        elif typ == b"IEND":
            break
    w, h, depth, ctype, _comp, _filt, interlace = hdr
    if ctype not in (0, 2, 4, 6) or depth not in (8, 16) or interlace:
        raise ValueError(f"{path}: PNG colour type {ctype}, depth {depth}, interlace "
                         f"{interlace} not supported here")
    ch = {0: 1, 2: 3, 4: 2, 6: 4}[ctype]
    bpp = ch * depth // 8
    stride = w * bpp
    raw = zlib.decompress(b"".join(idat))
    prev = bytearray(stride)
    rows = []
    for y in range(h):
        base = y * (stride + 1)
        f = raw[base]
        line = bytearray(raw[base + 1:base + 1 + stride])
        if f == 1:
            for i in range(bpp, stride):
                line[i] = (line[i] + line[i - bpp]) & 255
        elif f == 2:
            line = bytearray((a + b) & 255 for a, b in zip(line, prev))
        elif f == 3:
            for i in range(stride):
                left = line[i - bpp] if i >= bpp else 0
                line[i] = (line[i] + ((left + prev[i]) >> 1)) & 255
        elif f == 4:
            for i in range(stride):
                a = line[i - bpp] if i >= bpp else 0
                b = prev[i]
                c = prev[i - bpp] if i >= bpp else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pr = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pr) & 255
        elif f != 0:
            raise ValueError(f"{path}: bad PNG filter {f} in row {y}")
        prev = line
        rows.append(line[::2] if depth == 16 else line)
    return w, h, ch, rows


def mask_board(path):
    """Board image -> hit mask: a pixel is a hit unless it has the background colour."""
    w, h, ch, rows = png_read(path)
    bg = bytes(BACKGROUND)
    return w, h, [row[x * ch:x * ch + 3] != bg for row in rows for x in range(w)]


def mask_pov(path):
    """POV-Ray silhouette -> hit mask: any channel >= 128 (pov_pixel_hit)."""
    w, h, ch, rows = png_read(path)
    n = min(ch, 3)
    return w, h, [max(row[x * ch:x * ch + n]) >= 128 for row in rows for x in range(w)]


# ---- running things ------------------------------------------------------------------

class Runs:
    """The runs of a sweep: tm3 sweep's JSON lines (one per run) of the plan
    docs/results/plan.json. render() and pov() look a run up by its point (scene,
    size, options) and keep every command, its result and its time; a point the
    results lack is a failure of this document, and so is a run that failed."""

    def __init__(self, path):
        self.path = path
        self.records = {}           # point key -> the point's last record
        self.sweep_of = {}          # command -> name of the plan's sweep that ran it
        self.commands = []          # (section, command string)
        self.failures = []
        self.used = set()
        self.n = 0
        self.starts, self.ends = [], []
        try:
            f = open(path)
        except OSError as e:
            sys.exit(f"results.py: {path}: {e.strerror} (make results runs the sweep first)")
        with f:
            for lineno, line in enumerate(f, 1):
                try:
                    r = json.loads(line)
                    key = self.key(r["point"])
                    r["ok"], r["command"]  # noqa: B018 (both must be there)
                except (ValueError, KeyError, TypeError, AttributeError) as e:
                    sys.exit(f"results.py: {path}:{lineno}: not a tm3 sweep record ({e})")
                self.records[key] = r   # a point's last line wins (--resume reruns failures)
                if isinstance(r.get("sweep"), str):
                    self.sweep_of[r["command"]] = r["sweep"]
        self.loads = [r["load1"] for r in self.records.values() if isinstance(r.get("load1"), (int, float))]
        for r in self.records.values():
            if isinstance(r.get("started"), (int, float)) and isinstance(r.get("wall_s"), (int, float)):
                self.starts.append(r["started"])
                self.ends.append(r["started"] + r["wall_s"])

    @staticmethod
    def key(point):
        """A point as tm3 sweep expands it, independent of key order and value types."""
        p = dict(point)
        if p.get("command", "render") == "render":
            p.pop("command", None)
        if p.get("image") is True:
            p["image"] = "png"
        if p.get("image") is False:
            p.pop("image")
        for k in [k for k, v in p.items() if v is False]:
            p.pop(k)
        return tuple(sorted((k, json.dumps(v) if isinstance(v, bool) else str(v)) for k, v in p.items()))

    def lookup(self, section, point):
        """The run of point: its stats (render) or --json result (export-pov) with 'cmd',
        'elapsed', 'cpu_all', 'csw_all' and 'png', or None (recorded as a failure)."""
        self.n += 1
        key = self.key(point)
        r = self.records.get(key)
        if r is None:
            desc = " ".join(f"{k}={v}" for k, v in key)
            self.failures.append((desc, f"no run of this point in {self.path} (is it in the plan?)"))
            log(f"    missing: {desc}")
            return None
        self.used.add(key)
        self.commands.append((section, r["command"]))
        if not r["ok"]:
            self.failures.append((r["command"], r.get("error") or f"exit status {r.get('status')}"))
            return None
        res = dict(r.get("stats") or r.get("result") or {})
        res["cmd"] = r["command"]
        res["elapsed"] = r.get("wall_s")
        # user + system time of the command and every process it waited for (the
        # embedded board and its four chip processes), as tm3 sweep measured it
        res["cpu_all"] = r.get("cpu_s")
        res["csw_all"] = r.get("csw")
        img = (r.get("files") or {}).get("image")
        if img:
            res["png"] = img
        return res

    def distinct(self):
        """How many runs the document used, and their wall and CPU seconds."""
        rs = [self.records[k] for k in self.used]
        return (len(rs), sum(r.get("wall_s") or 0 for r in rs), sum(r.get("cpu_s") or 0 for r in rs))

    def unused(self):
        return [r["command"] for k, r in self.records.items() if k not in self.used]

    def render(self, section, scene, size, opts=(), png=False):
        point = {"scene": scene, "size": size}
        i = 0
        while i < len(opts):
            name = opts[i].lstrip("-")
            if i + 1 < len(opts) and not opts[i + 1].startswith("--"):
                point[name] = opts[i + 1]
                i += 2
            else:
                point[name] = True
                i += 1
        if png:
            point["image"] = "png"
        return self.lookup(section, point)

    def pov(self, section, scene, size, silhouette=False, rep=0):
        point = {"command": "export-pov", "scene": scene, "size": size, "image": "png"}
        if silhouette:
            point["silhouette"] = True
        else:
            point["tag"] = rep          # the repetitions of one command
        return self.lookup(section, point)


# ---- the words: tools/results_template.md ---------------------------------------------

TEMPLATE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results_template.md")


class Prose:
    """The template's blocks ("%% name" to the next "%% " line, "%#" lines are comments),
    each a string.Template; prose(name, key=value...) fills one in."""

    def __init__(self, path):
        self.path = path
        self.blocks = {}
        self.used = set()
        try:
            f = open(path, encoding="utf-8")
        except OSError as e:
            sys.exit(f"results.py: template {path}: {e.strerror}")
        name, lines = None, []
        with f:
            for lineno, line in enumerate(f, 1):
                line = line.rstrip("\n")
                if line.startswith("%#"):
                    continue
                if line.startswith("%% "):
                    if name is not None:
                        self.blocks[name] = "\n".join(lines).rstrip("\n")
                    name, lines = line[3:].strip(), []
                    if not name or name in self.blocks:
                        sys.exit(f"results.py: {path}:{lineno}: block name "
                                 f"'{name}' is empty or used twice")
                elif name is None:
                    if line.strip():
                        sys.exit(f"results.py: {path}:{lineno}: text before the first '%% name' line")
                else:
                    lines.append(line)
        if name is not None:
            self.blocks[name] = "\n".join(lines).rstrip("\n")

    def __call__(self, block, /, **values):
        if block not in self.blocks:
            sys.exit(f"results.py: {self.path} has no block '%% {block}'")
        self.used.add(block)
        try:
            return string.Template(self.blocks[block]).substitute(values)
        except KeyError as e:
            sys.exit(f"results.py: {self.path}, block '{block}': placeholder ${e.args[0]} "
                     "is not one results.py fills in there")
        except ValueError as e:
            sys.exit(f"results.py: {self.path}, block '{block}': {e} (write $$ for a dollar sign)")

    def unused(self):
        return sorted(set(self.blocks) - self.used)


def scene_list(items, f):
    """'`sc` f(v), ...' for (scene, value) pairs."""
    return ", ".join(f"`{sc}` {f.format(v)}" for sc, v in items)


# ---- gnuplot -------------------------------------------------------------------------

class Charts:
    """Writes each chart's data and gnuplot script, runs gnuplot, and keeps what made
    each figure (its script, data and run commands) for figures.json."""

    def __init__(self, outdir, relout, prose, sweep_of):
        self.outdir = outdir           # docs/results as the filesystem sees it
        self.relout = relout           # docs/results as the commands in the doc name it
        self.prose = prose
        self.sweep_of = sweep_of       # run command -> the plan's sweep that made it
        self.gnuplot = shutil.which("gnuplot")
        self.made = {}                 # name -> gnuplot command, or None if skipped
        self.figures = {}              # name -> what figures.json says of it
        self.errors = []

    def chart(self, name, data_text, script):
        dat = os.path.join(self.outdir, name + ".dat")
        gp = os.path.join(self.outdir, name + ".gp")
        png = os.path.join(self.outdir, name + ".png")
        with open(dat, "w") as f:
            f.write(data_text)
        header = (f"# {self.relout}/{name}.gp: written by tools/results.py; run from the "
                  f"repository root:\n#   gnuplot {self.relout}/{name}.gp\n"
                  "set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced\n"
                  f"set output '{self.relout}/{name}.png'\n"
                  f"DAT = '{self.relout}/{name}.dat'\n")
        with open(gp, "w") as f:
            f.write(header + script)
        cmd = f"gnuplot {self.relout}/{name}.gp"
        if os.path.exists(png):
            os.remove(png)             # no chart from an earlier run may stand for this one
        if not self.gnuplot:
            self.made[name] = None
            return
        p = subprocess.run([self.gnuplot, gp], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
        if p.returncode != 0 or not os.path.exists(png):
            self.errors.append((name, p.stderr.strip()))
            self.made[name] = None
            return
        self.made[name] = cmd

    def md(self, name, alt, sources, made_by=None):
        """The figure for the page, naming the plan sweeps behind it (or made_by, a block
        saying what else made it); its commands go to figures.json."""
        sweeps = [] if made_by else list(dict.fromkeys(
            self.sweep_of[c] for c in sources if self.sweep_of.get(c)))
        self.figures[name] = dict(
            gnuplot=f"gnuplot {self.relout}/{name}.gp", script=f"{self.relout}/{name}.gp",
            data=f"{self.relout}/{name}.dat", png=f"{self.relout}/{name}.png",
            drawn=self.made.get(name) is not None, plan_sweeps=sweeps,
            commands=[c for c in sources if c])
        T = self.prose
        names = (T(made_by) if made_by else
                 "plan " + ", ".join(f"`{s}`" for s in sweeps) if sweeps else "see figures.json")
        if self.made.get(name) is None:
            why = T("chart.why.failed" if self.gnuplot else "chart.why.nognuplot")
            return T("chart.missing", name=name, why=why, rel=self.relout, sweeps=names) + "\n"
        return T("chart", name=name, alt=alt, rel=self.relout, sweeps=names) + "\n"


# ---- the measurements ----------------------------------------------------------------

def has_option(tm3, sub, opt):
    p = subprocess.run([tm3, sub, "--help"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                       text=True)
    return opt in p.stdout


def linear_fit(xs, ys):
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx
    return my - b * mx, b


def datapath_tests(d):
    """Ray tests the datapaths did: each triangle and each of a box's 6 quads, per ray slot."""
    return (d.get("triangle_tests") or 0) + 6 * (d.get("node_tests") or 0)


def hw_s(d):
    """Emulated hardware seconds of a render (cycles at the run's own clock)."""
    if not d:
        return None
    if d.get("hw_seconds") is not None:
        return d["hw_seconds"]
    return d["cycles"] / d["clock_hz"]


def profile_clock_hz(tm3, name):
    """The clock of board profile `name` as the render library defines it (one
    definition: hostdrv/render/render.c, printed by `tm3 render --list-profiles`)."""
    try:
        p = subprocess.run([tm3, "render", "--list-profiles"], capture_output=True, text=True, timeout=30)
        for line in p.stdout.splitlines():
            prof = json.loads(line)
            if prof.get("profile") == name:
                return float(prof["clock_hz"])
    except (OSError, subprocess.SubprocessError, ValueError, KeyError) as e:
        sys.exit(f"results.py: {tm3} render --list-profiles: {e}")
    sys.exit(f"results.py: {tm3} render --list-profiles names no profile '{name}'")


def main():
    ap = argparse.ArgumentParser(description="Benchmarks against the paper and POV-Ray (issue 6).")
    ap.add_argument("--tm3", default="build/tm3", help="the tm3 tool whose options are asked "
                    "(--help) and that the sweep ran (default build/tm3)")
    ap.add_argument("--runs", required=True, help="the sweep's results: tm3 sweep PLAN -o RUNS.jsonl")
    ap.add_argument("--plan", help="the plan the sweep ran, named in the document (default "
                    "docs/results/plan.json, with --quick plan-quick.json)")
    ap.add_argument("--sweep", help="the sweep command, for the document (default: tm3 sweep PLAN)")
    ap.add_argument("--out", help="directory for results.md and results/ (default: results next "
                    "to tm3, with --quick results-quick; docs only when asked, as make "
                    "results-update does)")
    ap.add_argument("--template", default=TEMPLATE, help="the words of the documents (default "
                    "tools/results_template.md beside this script)")
    ap.add_argument("--quick", action="store_true", help="small sizes, for development (RESULTS_QUICK=1)")
    args = ap.parse_args()
    if os.environ.get("RESULTS_QUICK") not in (None, "", "0"):
        args.quick = True
    if not args.plan:
        args.plan = "docs/results/plan-quick.json" if args.quick else "docs/results/plan.json"
    if not args.sweep:
        args.sweep = f"{args.tm3} sweep {args.plan} -o {args.runs}"

    if not args.out:
        args.out = os.path.join(os.path.dirname(args.tm3) or ".",
                                "results-quick" if args.quick else "results")
    t_start = time.monotonic()
    tm3 = args.tm3
    if not os.access(tm3, os.X_OK):
        sys.exit(f"results.py: '{tm3}' is not an executable tm3 tool (build it with make)")
    global PROTO_HZ
    PROTO_HZ = profile_clock_hz(tm3, "prototype")
    outdir = os.path.join(args.out, "results")
    os.makedirs(outdir, exist_ok=True)
    P = QUICK if args.quick else FULL
    runs = Runs(args.runs)
    prose = Prose(args.template)
    charts = Charts(outdir, outdir, prose, runs.sweep_of)
    has_profile = has_option(tm3, "render", "--profile")
    povray = os.environ.get("TM3_POVRAY") or shutil.which("povray")
    if not charts.gnuplot:
        log("results.py: gnuplot not found (apt-get install gnuplot-nox): writing tables only, no charts")
    if not has_profile:
        log("results.py: this tm3 render has no --profile option: the enhanced-system runs "
            "(section 6) are skipped and the prototype runs use the default board")
    if not povray:
        log("results.py: povray not found: the POV-Ray sections are skipped")
    proto = ["--profile", "prototype"] if has_profile else []
    paper_opts = proto + ["--traversal", "paper", "--controllers", "2"]

    # -- 1a. resolution fit: landscape-a at a few square sizes -------------------------
    fit_runs = {}
    for s in P["fit"]:
        fit_runs[s] = runs.render("1. resolution fit", "landscape-a", s, paper_opts, png=True)
    pts = [(s * s, d["cycles"]) for s, d in fit_runs.items() if d]
    fit = None
    if len(pts) >= 2:
        a, b = linear_fit([p for p, _ in pts], [c for _, c in pts])
        target = PAPER["landscape-a"][2] * PROTO_HZ
        px = (target - a) / b
        fit = dict(a=a, b=b, pixels=px, side_exact=math.sqrt(px) if px > 0 else None)
        fit["side"] = int(round(fit["side_exact"])) if fit["side_exact"] else None
    res = P.get("paper_res") or P["plan_res"]
    if fit and not args.quick and fit["side"] != res:
        fit["plan_differs"] = True
        log(f"results.py: the fit now gives {fit['side']}x{fit['side']}, the plan's Table 1 runs are "
            f"at {res}x{res}: change both in {args.plan} and tools/results.py (FULL['plan_res'])")
    big = P["big"]

    # -- 1b. the five scenes at that resolution and at 512x512 (prototype profile) -------
    table = {res: {}, big: {}}
    for size in (res, big):
        for sc in SCENES:
            if sc == "landscape-a" and fit_runs.get(size):
                table[size][sc] = fit_runs[size]
                continue
            table[size][sc] = runs.render(f"1. Table 1 at {size}x{size}", sc, size,
                                          paper_opts, png=True)

    # -- 6. the enhanced profile at the paper's resolution ------------------------------
    enh = {}
    if has_profile:
        for sc in SCENES:
            enh[sc] = runs.render("6. enhanced system", sc, res,
                                  ["--profile", "enhanced", "--traversal", "paper"])

    # -- 2./3. POV-Ray: timing (flat colours) and silhouettes ---------------------------
    pov_t = {res: {}, big: {}}
    pov_s = {res: {}, big: {}}
    if povray:
        for size in (res, big):
            for sc in SCENES:
                reps = [runs.pov(f"2. POV-Ray timing at {size}x{size}", sc, size, rep=r)
                        for r in range(P["pov_reps"])]
                reps = [r for r in reps if r]
                if reps:
                    reps.sort(key=lambda r: r["parse_cpu_s"] + r["trace_cpu_s"])
                    med = dict(reps[len(reps) // 2])
                    pt = [r["parse_cpu_s"] + r["trace_cpu_s"] for r in reps]
                    med["pt_min"], med["pt_max"], med["n"] = min(pt), max(pt), len(reps)
                    med["cpu_med"] = statistics.median(r["cpu_s"] for r in reps)
                    med["cmds"] = [r["cmd"] for r in reps]
                    med["wall_med"] = statistics.median(r["wall_s"] for r in reps)
                    pov_t[size][sc] = med
                pov_s[size][sc] = runs.pov(f"3. POV-Ray silhouette at {size}x{size}", sc,
                                           size, silhouette=True)

    # board hit/miss vs POV-Ray hit/miss, pixel by pixel
    cmp_bp = {res: {}, big: {}}
    for size in (res, big):
        for sc in SCENES:
            d, s = table[size].get(sc), pov_s[size].get(sc)
            if not d or not s or "png" not in d:
                continue
            try:
                wb, hb, mb = mask_board(d["png"])
                wp, hp, mp = mask_pov(s["png"])
            except (OSError, ValueError) as e:
                runs.failures.append((f"mask {sc} {size}", str(e)))
                continue
            if (wb, hb) != (wp, hp):
                runs.failures.append((f"mask {sc} {size}", "image sizes differ"))
                continue
            board_only = sum(1 for x, y in zip(mb, mp) if x and not y)
            pov_only = sum(1 for x, y in zip(mb, mp) if y and not x)
            cmp_bp[size][sc] = dict(board_hits=sum(mb), pov_hits=sum(mp), board_only=board_only,
                                    pov_only=pov_only, pixels=len(mb),
                                    stats_hits=d.get("hit_pixels"))

    # -- 5. speed against accuracy ---------------------------------------------------------
    ts = P["tradeoff"]
    configs = [  # (key, label, options)
        ("paper-fast", "hierarchy, paper rule, fast", ["--traversal", "paper", "--fidelity", "fast"]),
        ("paper-cycle", "hierarchy, paper rule, cycle", ["--traversal", "paper", "--fidelity", "cycle"]),
        ("exact-fast", "hierarchy, exact rule, fast", ["--traversal", "exact", "--fidelity", "fast"]),
        ("exact-cycle", "hierarchy, exact rule, cycle", ["--traversal", "exact", "--fidelity", "cycle"]),
        ("brute-fast", "brute force, fast", ["--hierarchy", "off", "--fidelity", "fast"]),
        ("brute-cycle", "brute force, cycle", ["--hierarchy", "off", "--fidelity", "cycle"]),
    ]
    has_formats = has_option(tm3, "render", "--div-bits") and has_option(tm3, "render", "--dir-bits")
    if has_formats:
        configs += [
            ("dir-8", "paper rule, 8-bit ray directions",
             ["--traversal", "paper", "--fidelity", "fast", "--dir-bits", "8"]),
            ("div-16", "paper rule, 16-bit divider",
             ["--traversal", "paper", "--fidelity", "fast", "--div-bits", "16"]),
        ]
    if has_profile:
        configs += [
            ("enh-paper", "enhanced, paper rule", ["--profile", "enhanced", "--traversal", "paper"]),
            ("enh-exact", "enhanced, exact rule", ["--profile", "enhanced", "--traversal", "exact"]),
        ]
    trade = {}
    trade_skipped = []
    for sc in SCENES:
        est = ts * ts * PAPER[sc][0]
        for key, label, opts in configs:
            if key.startswith("brute"):
                ok = est <= BRUTE_CYCLE_BUDGET or (key == "brute-fast" and sc in BRUTE_BIG
                                                   and est <= BRUTE_BIG_BUDGET and not args.quick)
                if not ok:
                    trade_skipped.append((sc, label, est))
                    continue
            o = opts if key.startswith("enh") else proto + opts
            trade[(sc, key)] = runs.render(f"5. speed vs accuracy at {ts}x{ts}", sc, ts, o)

    def per_scene(sect, size, variants):
        """One run per scene and (key, options) variant, scene by scene: {(scene, key): run}."""
        return {(sc, key): runs.render(sect, sc, size, opts) for sc in SCENES for key, opts in variants}

    # -- 5b. number formats: one sweep per format, the rest at the defaults -------------
    fmts = {}
    fs = P["formats"]
    fast_paper = proto + ["--traversal", "paper", "--fidelity", "fast"]
    if has_formats:
        fmts = per_scene(f"5b. number formats at {fs}x{fs}", fs,
                         [("base", fast_paper)]
                         + [(f"dir{b}", fast_paper + ["--dir-bits", str(b)]) for b in DIR_BITS]
                         + [(f"div{b}", fast_paper + ["--div-bits", str(b)]) for b in DIV_BITS]
                         # one controller: every leaf waits for its results
                         + [(f"c1div{b}", fast_paper + ["--controllers", "1", "--div-bits", str(b)])
                            for b in (16, 31)])
    else:
        log("results.py: this tm3 render has no --dir-bits/--div-bits: no number-format points")

    # -- 5c. fidelity levels: exact, temporal decoupling, untimed -----------------------
    levels = {}
    has_levels = has_option(tm3, "render", "--quantum") and has_option(tm3, "render", "untimed")
    if has_levels:
        levels = per_scene(f"5c. fidelity levels at {fs}x{fs}", fs,
                           [("exact", fast_paper)]
                           + [(f"q{q}", fast_paper + ["--quantum", str(q)]) for q in QUANTA]
                           + [("untimed", proto + ["--traversal", "paper", "--fidelity", "untimed"])]
                           # the same levels with all four chips in one process (issue 24)
                           + ([("one", fast_paper + ["--placement", "one"]),
                               ("untimed-one", proto + ["--traversal", "paper", "--fidelity", "untimed",
                                                        "--placement", "one"])]
                              if has_option(tm3, "render", "--placement") else []))
    else:
        log("results.py: this tm3 render has no --quantum / --fidelity untimed: no fidelity-level points")

    total = time.monotonic() - t_start

    # ---- charts and the documents -----------------------------------------------------
    write_doc(args, P, runs, charts, fit, fit_runs, res, big, table, enh, pov_t, pov_s,
              cmp_bp, trade, configs, trade_skipped, has_profile, povray, total,
              fmts, has_formats, levels, has_levels)
    for cmd in runs.unused():  # after the document: its sections look runs up too
        log(f"results.py: warning: a run in {args.runs} feeds no figure: {cmd}")
    if prose.unused():   # blocks for conditions that did not arise this time
        log(f"results.py: {len(prose.unused())} blocks of {prose.path} not needed this time: "
            + ", ".join(prose.unused()))
    log(f"results.py: wrote {os.path.join(args.out, 'results.md')}, tables.md, figures.json and "
        f"{len([v for v in charts.made.values() if v])} charts in {outdir} "
        f"({runs.distinct()[0]} runs)")
    if runs.failures:
        log(f"results.py: {len(runs.failures)} run(s) failed; see the document's last section")
    if charts.errors:
        for name, err in charts.errors:
            log(f"results.py: gnuplot failed on {name}: {err}")


def machine_info(tm3, povray):
    cpu = "?"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    pov_v = "?"
    if povray:
        p = subprocess.run([povray, "--version"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
        for line in p.stdout.splitlines():
            if line.startswith("POV-Ray"):
                pov_v = line.strip()
    gp_v = "not installed"
    if shutil.which("gnuplot"):
        p = subprocess.run(["gnuplot", "--version"], stdout=subprocess.PIPE, text=True)
        gp_v = p.stdout.strip()
    git = "?"
    p = subprocess.run(["git", "describe", "--always", "--dirty"], stdout=subprocess.PIPE,
                       stderr=subprocess.DEVNULL, text=True)
    if p.returncode == 0:
        git = p.stdout.strip()
    return dict(cpu=cpu, cores=os.cpu_count(), pov=pov_v, gnuplot=gp_v, git=git,
                python=platform.python_version(), kernel=platform.release())


# ---- the documents: results.md and results/tables.md ------------------------------------

class Doc:
    """The page and its companion of per-run tables, written from the template's blocks:
    para() a paragraph, head() a table's head (rows follow with row()), and the same
    with t_ for tables.md; findings() collects the page's summary lines."""

    def __init__(self, prose, charts):
        self.T = prose
        self.charts = charts
        self.page, self.tab, self.found = [], [], []

    def para(self, block, /, **v):
        self.page.append(self.T(block, **v) + "\n")

    def head(self, block, /, **v):
        self.page.append(self.T(block, **v))

    def row(self, line):
        self.page.append(line)

    def text(self, s):
        self.page.append(s)

    def t_head(self, block, /, **v):
        self.tab.append(self.T(block, **v))

    def t_row(self, line):
        self.tab.append(line)

    def finding(self, block, /, **v):
        self.found.append(self.T(block, **v))

    def chart(self, name, alt, sources, made_by=None):
        self.page.append(self.charts.md(name, alt, sources, made_by))


def pov_row(sc, t, d):
    """One scene's row of a POV-Ray timing table."""
    if not t:
        return f"| `{sc}` | failed | | | | | | | | {PAPER[sc][3]}× |"
    pt = t["parse_cpu_s"] + t["trace_cpu_s"]
    return (f"| `{sc}` | {t['parse_cpu_s']:.3f} | {t['trace_cpu_s']:.3f} | {pt:.3f} "
            f"({t['pt_min']:.3f} … {t['pt_max']:.3f}) | {t['cpu_med']:.3f} | "
            f"{t['wall_med']:.2f} | {fmt_ms(hw_s(d))} ms | "
            f"{fmt(ratio(pt, hw_s(d)), 2)}× | {fmt(ratio(t['trace_cpu_s'], hw_s(d)), 2)}× | "
            f"{PAPER[sc][3]}× |")


def write_doc(args, P, runs, charts, fit, fit_runs, res, big, table, enh, pov_t, pov_s,
              cmp_bp, trade, configs, trade_skipped, has_profile, povray, total,
              fmts, has_formats, levels, has_levels):
    doc = Doc(charts.prose, charts)
    T = doc.T
    info = machine_info(args.tm3, povray)
    rel = charts.relout

    doc.para("title", plan=args.plan, rel=rel)
    if args.quick:
        doc.para("quick", res=res, big=big)
    machine_at = len(doc.page)    # filled in at the end, once every run has been looked up
    doc.para("settings", profile=T("settings.profile" if has_profile else "settings.noprofile"))
    findings_at = len(doc.page)

    t1_cmds = write_table1(doc, args, P, fit, fit_runs, res, big, table)
    write_povray(doc, P, povray, pov_t, table, res, big, t1_cmds)
    write_accuracy(doc, pov_s, cmp_bp, table, res, big)
    write_speed(doc, table, trade, res, big, P, t1_cmds)
    write_trade(doc, trade, configs, trade_skipped, has_profile, has_formats, P["tradeoff"])
    if has_formats:
        write_formats(doc, fmts, P["formats"])
    if has_levels:
        write_levels(doc, levels, P["formats"], fmts if has_formats else {})
    write_enhanced(doc, enh, table, res, pov_t)
    write_stability(doc, runs, table, res, has_profile, args.tm3)

    # ---- how it was made, failures --------------------------------------------------
    timing_md = os.path.join(charts.outdir, "sweep_timing.md")
    doc.para("made", sweep=args.sweep, plan=args.plan, tm3=args.tm3, runs=args.runs,
             quick=" --quick" if args.quick else "", rel=rel,
             timing=T("made.timing") if os.path.exists(timing_md) else "")
    if runs.failures or charts.errors:
        doc.head("failures")
        for cmd, msg in runs.failures:
            doc.row(f"- `{cmd}`: {msg}")
        for name, msg in charts.errors:
            doc.row(f"- gnuplot on `{name}`: {msg}")
        doc.row("")
    if doc.found:
        doc.page[findings_at:findings_at] = [T("findings")] + doc.found + [""]
    n_used, wall_sum, cpu_sum = runs.distinct()
    timing = (T("machine.timing", span=f"{(max(runs.ends) - min(runs.starts)) / 60:.1f}",
                wall=f"{wall_sum / 60:.1f}", cpu=f"{cpu_sum / 60:.1f}")
              if runs.starts else T("machine.notiming"))
    load = (T("machine.load", lo=f"{min(runs.loads):.1f}", hi=f"{max(runs.loads):.1f}",
              med=f"{statistics.median(runs.loads):.1f}") if runs.loads else "")
    doc.page.insert(machine_at, T("machine", cores=info["cores"], cpu=info["cpu"], kernel=info["kernel"],
                                  pov=info["pov"], gnuplot=info["gnuplot"], git=info["git"],
                                  nruns=n_used, sweep=args.sweep, timing=timing, load=load) + "\n")

    os.makedirs(args.out, exist_ok=True)
    write_text(os.path.join(args.out, "results.md"), "\n".join(doc.page))
    write_text(os.path.join(charts.outdir, "tables.md"),
               "\n".join([T("tables", runs=args.runs, plan=args.plan) + "\n"] + doc.tab))
    dump = dict(quick=args.quick, resolution=res, big=big, fit=fit, machine=info,
                total_seconds=total, sweep=args.sweep, plan=args.plan,
                table={str(k): v for k, v in table.items()},
                enhanced=enh, pov_timing={str(k): v for k, v in pov_t.items()},
                pov_silhouette={str(k): v for k, v in pov_s.items()},
                board_vs_pov={str(k): v for k, v in cmp_bp.items()},
                tradeoff={f"{k[0]} {k[1]}": v for k, v in trade.items()},
                formats={f"{k[0]} {k[1]}": v for k, v in fmts.items()},
                levels={f"{k[0]} {k[1]}": v for k, v in levels.items()},
                failures=runs.failures)
    write_text(os.path.join(charts.outdir, "runs.json"), json.dumps(dump, indent=1, sort_keys=True))
    sections = {}
    for section, cmd in runs.commands:
        sections.setdefault(section, [])
        if cmd not in sections[section]:
            sections[section].append(cmd)
    figs = dict(about="The commands behind every figure of results.md: per chart its gnuplot "
                "command, data file, the plan's sweeps that feed it and every run command "
                "its data came from; per section of the page the run commands it used. "
                "Written by tools/results.py.",
                sweep=args.sweep, plan=args.plan,
                results=f"python3 tools/results.py --tm3 {args.tm3} --runs {args.runs}"
                + (" --quick" if args.quick else ""),
                figures=charts.figures, sections=sections)
    write_text(os.path.join(charts.outdir, "figures.json"),
               json.dumps(figs, indent=1, sort_keys=True) + "\n")


def write_text(path, text):
    """Writes a file whole or not at all (a temporary file, then a rename)."""
    with open(path + ".tmp", "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(path + ".tmp", path)


# ---- 1. Table 1 --------------------------------------------------------------------------

def write_table1(doc, args, P, fit, fit_runs, res, big, table):
    """Section 1: the resolution fit, Table 1 at two sizes, the cycles, the pattern;
    returns the commands of the Table 1 runs (other charts use them too)."""
    T, charts = doc.T, doc.charts
    doc.para("s1", sizes=", ".join(f"{s}²" for s in P["fit"]))
    doc.t_head("tables.fitruns")
    for s, d in fit_runs.items():
        if not d:
            doc.t_row(f"| {s}² | {s * s:,} | failed | | | |")
            continue
        r = d["cycles"] - (fit["a"] + fit["b"] * s * s) if fit else None
        doc.t_row(f"| {s}² | {s * s:,} | {d['cycles']:,} | {d['cycles'] / (s * s):.1f} | "
                  f"{fmt_ms(hw_s(d))} ms | {fmt_pct(ratio(r, d['cycles']), 2)} |")
    doc.t_row("")
    sizes = [(256, 256), (320, 240), (320, 320), (400, 300), (512, 384), (512, 512), (640, 480)]
    if fit:
        maxres = max(abs(d["cycles"] - (fit["a"] + fit["b"] * s * s)) / d["cycles"]
                     for s, d in fit_runs.items() if d)
        doc.para("s1.fit", a=f"{fit['a']:,.0f}", b=f"{fit['b']:.2f}",
                 target=f"{0.29 * PROTO_HZ:,.0f}", pixels=f"{fit['pixels']:,.0f}",
                 side_exact=f"{fit['side_exact']:.1f}", side=fit["side"],
                 maxres=f"{100 * maxres:.2f}")

        def pred(ww, hh):
            return (fit["a"] + fit["b"] * ww * hh) / PROTO_HZ
        doc.t_head("tables.fit")
        for (ww, hh) in sizes:
            doc.t_row(f"| {ww}×{hh} | {ww * hh:,} | {1000 * pred(ww, hh):.0f} ms |")
        doc.t_row("")
        common = min(sizes, key=lambda s: abs(pred(*s) - 0.29))
        doc.para("s1.choice", res=res, quick=T("s1.choice.quick") if args.quick else "",
                 common=f"{common[0]}×{common[1]}", common_ms=f"{1000 * pred(*common):.0f}")
        if fit.get("plan_differs"):
            doc.para("s1.plan_differs", side=fit["side"], res=res, plan=args.plan)
        doc.finding("finding.fit", side=fit["side"])
        dat = "# pixels cycles hw_ms\n" + "".join(
            f"{s * s} {d['cycles']} {1000 * hw_s(d):.4f}\n" for s, d in fit_runs.items() if d)
        charts.chart("fit_resolution", dat, f"""set title 'landscape-a: hardware time at 50 MHz against image size (prototype, paper rule, 2 controllers)'
set xlabel 'pixels (square images)'
set ylabel 'emulated hardware time (ms)'
set key left top
set grid
a = {fit['a']!r}; b = {fit['b']!r}
set xrange [0:{max(max(s * s for s in fit_runs), fit['pixels']) * 1.1:.0f}]
set arrow from {fit['pixels']:.0f}, graph 0 to {fit['pixels']:.0f}, graph 1 nohead dt 2
set label 'fit: {fit['side']}x{fit['side']}' at {fit['pixels']:.0f}, graph 0.92 offset 1,0
plot (a + b*x)/50e3 title 'fit: cycles = a + b * pixels' lw 2, \\
     290 title 'paper: 0.29 s' dt 3 lw 2, \\
     DAT using 1:3 with points pt 7 ps 1.5 title 'measured'
""")
        doc.chart("fit_resolution", "landscape-a hardware time against pixels, with the fit",
                  [d["cmd"] for d in fit_runs.values() if d])

    doc.head("s1.table1", res=res, big=big)
    for sc in SCENES:
        d, e = table[res].get(sc), table[big].get(sc)
        pp = PAPER[sc][2]
        doc.row(f"| `{sc}` | {PAPER[sc][0]:,} | {pp * 1000:.0f} ms | {fmt_ms(hw_s(d))} ms | "
                f"{fmt(ratio(hw_s(d), pp), 2)} | {fmt_ms(hw_s(e))} ms | "
                f"{fmt_int(d and d['cycles'])} | {fmt_pct(d and d.get('datapath_utilization'), 1)} | "
                f"{fmt_pct(d and d.get('mismatch_vs_reference'))} |")
    doc.row("")
    doc.t_head("tables.cycles", res=res)
    for sc in SCENES:
        d = table[res].get(sc)
        if not d:
            continue
        px = d["pixels"]
        tt, nt = d.get("triangle_tests") or 0, d.get("node_tests") or 0
        doc.t_row(f"| `{sc}` | {fmt_pct(d['hit_pixels'] / px, 1)} | {d['cycles'] / px:.1f} | "
                f"{fmt(ratio(d.get('isect_records'), px), 1)} | {fmt_pct(ratio(6 * nt, tt + 6 * nt), 1)} | "
                f"{fmt(ratio(d.get('isect_records'), d.get('isect_requests')), 1)} | {tt / px:.1f} | "
                f"{nt / px:.1f} | {fmt_pct(d.get('datapath_utilization'), 1)} |")
    doc.t_row("")
    doc.para("s1.pattern")
    doc.t_head("tables.pattern", res=res, big=big)
    base_p = PAPER["landscape-a"][2]
    base_r = hw_s(table[res].get("landscape-a"))
    base_b = hw_s(table[big].get("landscape-a"))
    pat = {}
    for sc in SCENES:
        p = PAPER[sc][2] / base_p
        r = ratio(hw_s(table[res].get(sc)), base_r)
        b = ratio(hw_s(table[big].get(sc)), base_b)
        pat[sc] = (p, r, b)
        doc.t_row(f"| `{sc}` | {p:.2f} | {fmt(r, 2)} | {fmt(b, 2)} | {fmt(ratio(r, p), 2)} |")
    doc.t_row("")
    doc.text(pattern_text(doc, pat, table, res, big))
    dat = "# scene paper ours_res ours_big\n" + "".join(
        f"{sc} {pat[sc][0]:.4f} {pat[sc][1] if pat[sc][1] is not None else 'NaN'} "
        f"{pat[sc][2] if pat[sc][2] is not None else 'NaN'}\n" for sc in SCENES)
    charts.chart("pattern", dat, bar_chart(
        "Hardware time per scene, normalised to landscape-a (prototype, 50 MHz)",
        "time / landscape-a time", ["paper Table 1", f"ours {res}x{res}", f"ours {big}x{big}"]))
    t1_cmds = [d["cmd"] for size in (res, big) for d in table[size].values() if d]
    doc.chart("pattern", "hardware time per scene normalised to landscape-a, paper and ours", t1_cmds)
    dat = "# scene paper_ms ours_res_ms ours_big_ms\n" + "".join(
        f"{sc} {PAPER[sc][2] * 1000:.1f} {fmt_ms(hw_s(table[res].get(sc)), 3).replace('—', 'NaN')} "
        f"{fmt_ms(hw_s(table[big].get(sc)), 3).replace('—', 'NaN')}\n" for sc in SCENES)
    charts.chart("table1", dat, bar_chart(
        "Table 1: prototype hardware time at 50 MHz, paper and emulated", "hardware time (ms)",
        ["paper (resolution not stated)", f"ours {res}x{res}", f"ours {big}x{big}"]))
    doc.chart("table1", "Table 1: paper and emulated hardware times", t1_cmds)
    doc.para("s1.png", res=res, big=big)
    return t1_cmds


def pattern_text(doc, pat, table, res, big):
    """The findings under the pattern table; also the page's Table 1 finding."""
    T = doc.T
    ok = [sc for sc in SCENES if pat[sc][1] is not None]
    if len(ok) < len(SCENES):
        return T("s1.pattern.incomplete") + "\n"
    lines = []
    far = [(sc, pat[sc][1] / pat[sc][0]) for sc in SCENES if sc != "landscape-a"]
    close = [f"`{sc}` ({q:.2f})" for sc, q in far if 0.8 <= q <= 1.25]
    off = [f"`{sc}` ({q:.2f})" for sc, q in far if not 0.8 <= q <= 1.25]
    if close:
        lines.append(T("s1.pattern.close", list=", ".join(close)))
    if off:
        lines.append(T("s1.pattern.off", list=", ".join(off)))
    d = {sc: table[res].get(sc) for sc in SCENES}
    if all(d.values()):
        share = {sc: 6 * (x.get("node_tests") or 0) / ((x.get("triangle_tests") or 0)
                                                     + 6 * (x.get("node_tests") or 0))
                 for sc, x in d.items()}
        rpp = {sc: x["isect_records"] / x["pixels"] for sc, x in d.items()
               if x.get("isect_records")}
        small = ("sphere", "tm3-model")
        lo_s, hi_s = (round(100 * min(share[s] for s in small)),
                      round(100 * max(share[s] for s in small)))
        rpr = {sc: x["isect_records"] / x["isect_requests"] for sc, x in d.items()
               if x.get("isect_records") and x.get("isect_requests")}
        costly = all(pat[s][1] / pat[s][0] > 1.25 for s in small)   # the sentence's claim
        if len(rpp) == len(SCENES) and len(rpr) == len(SCENES) and costly:
            lines.append(T("s1.pattern.small",
                           share=f"{lo_s} %" if lo_s == hi_s else f"{lo_s}–{hi_s} %",
                           share_la=f"{100 * share['landscape-a']:.0f}",
                           rpp=scene_list([(s, rpp[s]) for s in small], "{:.0f}"),
                           rpp_la=f"{rpp['landscape-a']:.0f}",
                           rpr=", ".join(f"{rpr[s]:.0f}" for s in small),
                           rpr_la=f"{rpr['landscape-a']:.0f}",
                           hit_sphere=f"{100 * d['sphere']['hit_pixels'] / d['sphere']['pixels']:.0f}",
                           hit_tm3=f"{100 * d['tm3-model']['hit_pixels'] / d['tm3-model']['pixels']:.0f}"))
            t1 = {sc: ratio(hw_s(d[sc]), PAPER[sc][2]) for sc in SCENES}
            doc.finding("finding.table1", res=res, ratios=scene_list(t1.items(), "{:.2f}"),
                        close_pct=f"{100 * max(abs(t1[sc] - 1) for sc in SCENES if sc not in small):.0f}",
                        small=span([t1[sc] for sc in small], "{:.2f}"),
                        box=f"{lo_s} %" if lo_s == hi_s else f"{lo_s}–{hi_s} %")
    drift = max(abs(pat[sc][2] / pat[sc][1] - 1) for sc in SCENES if pat[sc][2])
    lines.append(T("s1.pattern.drift", drift=f"{100 * drift:.0f}", res=res, big=big))
    return " ".join(lines) + "\n"


# ---- 2. POV-Ray --------------------------------------------------------------------------

def write_povray(doc, P, povray, pov_t, table, res, big, t1_cmds):
    """Section 2: POV-Ray 3.7's times against the emulated prototype's."""
    T, charts = doc.T, doc.charts
    doc.para("s2", reps=P["pov_reps"], big=big)
    if not povray:
        doc.para("s2.skipped")
        return
    doc.head("s2.table", size=res)
    for sc in SCENES:
        t, d = pov_t[res].get(sc), table[res].get(sc)
        if not t:
            doc.row(f"| `{sc}` | failed | | | | {PAPER[sc][3]}× |")
            continue
        pt = t["parse_cpu_s"] + t["trace_cpu_s"]
        doc.row(f"| `{sc}` | {pt:.3f} ({t['pt_min']:.3f} … {t['pt_max']:.3f}) | {fmt_ms(hw_s(d))} ms | "
                f"{fmt(ratio(pt, hw_s(d)), 2)}× | {fmt(ratio(t['trace_cpu_s'], hw_s(d)), 2)}× | "
                f"{PAPER[sc][3]}× |")
    doc.row("")
    for size in (res, big):
        doc.t_head("tables.pov", size=size)
        for sc in SCENES:
            doc.t_row(pov_row(sc, pov_t[size].get(sc), table[size].get(sc)))
        doc.t_row("")
    t = pov_t[res]
    if len(t) == len(SCENES):
        parts = []
        la, rs = t.get("landscape-a"), t.get("rainstorm")
        pt = {sc: t[sc]["parse_cpu_s"] + t[sc]["trace_cpu_s"] for sc in SCENES}
        parts.append(T("s2.la", pt=f"{pt['landscape-a']:.3f}", res=res,
                       pct=f"{pt['landscape-a'] / 6.93 * 100:.1f}", parse=f"{la['parse_cpu_s']:.3f}"))
        parts.append(T("s2.la_rs", then=f"{6.93 / 0.29:.0f}",
                       today=f"{pt['landscape-a'] / pt['rainstorm']:.1f}"))
        sp = {sc: ratio(pt[sc], hw_s(table[res].get(sc))) for sc in SCENES}
        faster = [sc for sc in SCENES if sp[sc] is not None and sp[sc] > 1]
        if faster:
            parts.append(T("s2.faster", list=", ".join(f"`{s}`" for s in faster)))
            verdict = T("finding.pov.loses", faster=", ".join(f"`{s}`" for s in faster))
        else:
            parts.append(T("s2.beaten"))
            verdict = T("finding.pov.beats", speedups=", ".join(
                fmt(sp[sc], 2) + "×" for sc in SCENES))
        doc.text(" ".join(parts) + "\n")
        if rs:
            doc.finding("finding.pov", pov_la=f"{pt['landscape-a']:.3f}", res=res, pov_verdict=verdict)
    dat = "# scene paper today_res today_big paper_pov31_s pov37_res_s\n"
    for sc in SCENES:
        vals = []
        for size in (res, big):
            t, d = pov_t[size].get(sc), table[size].get(sc)
            v = ratio(t and t["parse_cpu_s"] + t["trace_cpu_s"], hw_s(d))
            vals.append("NaN" if v is None else f"{v:.5f}")
        t = pov_t[res].get(sc)
        dat += (f"{sc} {PAPER[sc][3]} {vals[0]} {vals[1]} {PAPER[sc][1]} "
                f"{(t['parse_cpu_s'] + t['trace_cpu_s']) if t else 'NaN'}\n")
    charts.chart("speedup", dat, f"""set title 'Hardware (prototype, 50 MHz) against POV-Ray: speedup = software time / hardware time'
set ylabel 'speedup (log scale)'
set logscale y
{HISTOGRAM}set key right top
set yrange [0.01:100]
set arrow from graph 0, first 1 to graph 1, first 1 nohead dt 2
plot DAT using 2:xtic(1) title 'paper: POV-Ray 3.1, 2 GHz P4', \\
     '' using 3 title 'today: POV-Ray 3.7 (parse+trace CPU), {res}x{res}', \\
     '' using 4 title 'today: POV-Ray 3.7 (parse+trace CPU), {big}x{big}'
""")
    doc.chart("speedup", "speedup of the hardware over POV-Ray, 2003 and today",
              [c for size in (res, big) for t in pov_t[size].values() for c in t["cmds"]] + t1_cmds)


# ---- 3. accuracy -------------------------------------------------------------------------

def write_accuracy(doc, pov_s, cmp_bp, table, res, big):
    """Section 3: hit/miss and triangle-id agreement of the board, POV-Ray and the reference."""
    T = doc.T
    doc.para("s3", big=big)
    for size in (res, big):
        head, row = (doc.head, doc.row) if size == res else (doc.t_head, doc.t_row)
        head("s3.table" if size == res else "tables.accuracy", size=size, pixels=f"{size * size:,}")
        for sc in SCENES:
            s, c, d = pov_s[size].get(sc), cmp_bp[size].get(sc), table[size].get(sc)
            a = "—" if not s else f"{s['disagree']:,} ({fmt_pct(s['disagreement'], 3)})"
            if c:
                n = c["board_only"] + c["pov_only"]
                b = (f"{n:,} ({fmt_pct(n / c['pixels'], 3)}; {c['board_only']:,} / "
                     f"{c['pov_only']:,})")
                chk = ("= hit_pixels" if c["stats_hits"] == c["board_hits"] else
                       f"{c['board_hits']:,} vs hit_pixels {c['stats_hits']}")
            else:
                b, chk = "—", "—"
            m = "—" if not d else (f"{d['mismatched_pixels']:,} "
                                   f"({fmt_pct(d['mismatch_vs_reference'], 3)})")
            row(f"| `{sc}` | {a} | {b} | {chk} | {m} |")
        row("")
    parts, pov_ref, board_pov = [], [], []
    for size in (res, big):
        s = [pov_s[size].get(sc) for sc in SCENES]
        c = [cmp_bp[size].get(sc) for sc in SCENES]
        d = [table[size].get(sc) for sc in SCENES]
        if all(s):
            pov_ref.append(f"{sum(x['disagree'] for x in s):,} of {5 * size * size:,} at {size}²")
        if all(c):
            n = sum(x["board_only"] + x["pov_only"] for x in c)
            board_pov.append(f"{n:,} ({100 * n / (5 * size * size):.3f} %) at {size}²")
        if size == res and all(s) and all(c) and all(d):
            doc.finding("finding.accuracy", pov_ref=sum(x["disagree"] for x in s),
                        pixels=f"{5 * size * size:,}", res=res,
                        board_pov=f"{100 * n / (5 * size * size):.3f}",
                        mismatch=span([x["mismatch_vs_reference"] * 100 for x in d], "{:.2f}") + " %")
    if pov_ref and board_pov:
        parts.append(T("s3.sums", pov_ref=" and ".join(pov_ref), board_pov=" and ".join(board_pov)))
    parts.append(T("s3.why"))
    doc.text(" ".join(parts) + "\n")


# ---- 4. emulator speed -------------------------------------------------------------------

def write_speed(doc, table, trade, res, big, P, t1_cmds):
    """Section 4: emulated cycles per host second, the bench's before/after and USB tables."""
    T, charts = doc.T, doc.charts
    doc.head("s4", res=res, big=big, ts=P["tradeoff"])
    speed = {}
    for size in (res, big):
        for sc in SCENES:
            d = table[size].get(sc)
            if d:
                speed[(sc, size)] = d["cycles"] / d["wall_seconds"]
    for sc in SCENES:
        d = table[res].get(sc)
        cpu = d and d.get("cpu_all")
        cr, cb = speed.get((sc, res)), speed.get((sc, big))
        c, f = trade.get((sc, "paper-cycle")), trade.get((sc, "paper-fast"))
        doc.row(f"| `{sc}` | {fmt(cr and cr / PROTO_HZ, 3)} | {fmt(cb and cb / PROTO_HZ, 3)} | "
                f"{fmt(ratio(d and d['cycles'], cpu) and ratio(d['cycles'], cpu) / 1e6, 2)} | "
                f"{fmt(f and f['cycles'] / f['wall_seconds'] / 1e6, 2)} | "
                f"{fmt(c and c['cycles'] / c['wall_seconds'] / 1e6, 2)} |")
    doc.row("")
    doc.t_head("tables.speed")
    for size in (res, big):
        for sc in SCENES:
            d = table[size].get(sc)
            if not d:
                continue
            cps = speed[(sc, size)]
            cpu, spr, csw = d.get("cpu_all"), d.get("sync_steps_per_request"), d.get("csw_all")
            doc.t_row(f"| `{sc}` | {size}² | {d['cycles']:,} | {d['wall_seconds']:.2f} | "
                      f"{d['elapsed']:.2f} | {fmt(cpu, 2)} | {cps / 1e6:.2f} M | "
                      f"{fmt(ratio(d['cycles'], cpu) and ratio(d['cycles'], cpu) / 1e6, 2)} M | "
                      f"{cps / PROTO_HZ:.3f} | {fmt_int(csw) if csw is not None else '–'} | "
                      f"{fmt(spr, 2) if spr is not None else '–'} |")
    doc.t_row("")
    doc.text(speed_text(doc, table, res, big) + "\n")
    dat = "# scene cps_res cps_big (million emulated cycles per host second)\n" + "".join(
        f"{sc} {speed.get((sc, res), float('nan')) / 1e6:.4f} "
        f"{speed.get((sc, big), float('nan')) / 1e6:.4f}\n" for sc in SCENES)
    charts.chart("emulator_speed", dat, f"""set title 'Emulator speed: emulated cycles per host second (fast fidelity, board wall time)'
set ylabel 'million emulated cycles per second'
set y2label 'real-time factor (emulated cycles per second / 50 MHz)'
set format y2 '%.3f'
{HISTOGRAM}set key left top
set yrange [0:*]
set y2range [0:*]
set link y2 via y/50 inverse y*50
set y2tics
set ytics nomirror
plot DAT using 2:xtic(1) title '{res}x{res}', '' using 3 title '{big}x{big}'
""")
    doc.chart("emulator_speed", "emulated cycles per host second per scene", t1_cmds)
    bench_md = os.path.join(charts.outdir, "bench_render.md")
    bench_dat = os.path.join(charts.outdir, "bench_render.dat")
    if os.path.exists(bench_md) and os.path.exists(bench_dat):
        with open(bench_md) as f:
            bench_table = f.read()
        with open(bench_dat) as f:
            rtf_dat = f.read()
        doc.para("s4.bench")
        doc.t_head("tables.bench")
        doc.t_row(bench_table)
        charts.chart("emulator_rtf", rtf_dat, """set title 'Real-time factor per scene: emulated seconds per wall second (1 = as fast as the prototype)'
set ylabel 'real-time factor (log scale)'
""" + HISTOGRAM + """set key left top
set logscale y
set yrange [0.005:2]
plot DAT using 2:xtic(1) title 'barrier, 256x256', '' using 3 title 'channel clocks, 256x256', '' using 4 title 'barrier, 512x512', '' using 5 title 'channel clocks, 512x512'
""")
        doc.chart("emulator_rtf", "real-time factor per scene, before and after",
                  ["make bench    # tm3-bench render --before build/before/build --render-dat docs/results/bench_render.dat"],
                  made_by="chart.bench")
    for section in ("usb", "placement"):   # make bench's tables, as it last wrote them
        md = os.path.join(charts.outdir, f"bench_{section}.md")
        if os.path.exists(md):
            with open(md) as f:
                doc.para(f"s4.{section}")
                doc.t_head(f"tables.{section}")
                doc.t_row(f.read())


def speed_text(doc, table, res, big):
    """The findings of section 4, from the section-1 runs' counters; also the page's finding."""
    T = doc.T
    d = [table[s].get(sc) for s in (res, big) for sc in SCENES]
    d = [x for x in d if x]
    if not d:
        return ""
    rtf = [x["cycles"] / x["wall_seconds"] / PROTO_HZ for x in d]
    doc.finding("finding.speed", rtf_lo=f"{min(rtf):.2f}", rtf_hi=f"{max(rtf):.2f}",
                rtf_med=f"{statistics.median(rtf):.2f}")
    txt = T("s4.speed", lo=f"{min(rtf):.2f}", hi=f"{max(rtf):.2f}", med=f"{statistics.median(rtf):.2f}")
    spr = [x["sync_steps_per_request"] for x in d if x.get("sync_steps_per_request")]
    if spr:
        txt += T("s4.speed.spr", lo=f"{min(spr):.1f}", hi=f"{max(spr):.1f}")
    st = [x for x in d if x.get("sync_steps") and x.get("wall_seconds")]
    if st:
        us = [x["wall_seconds"] / x["sync_steps"] * 1e6 for x in st]
        txt += T("s4.speed.step", lo=f"{min(us):.1f}", hi=f"{max(us):.1f}")
    cw = [x for x in d if x.get("chip_work_seconds") and x.get("wall_seconds")]
    if cw:
        frac, est = [], []
        for x in cw:
            work = sum(v for v in x["chip_work_seconds"] if v is not None)
            frac.append(work / x["wall_seconds"])
            if x.get("sync_steps"):
                est.append(x["wall_seconds"] / (work + x["sync_steps"] * 1e-6))
        txt += T("s4.speed.work", lo=f"{min(frac) * 100:.0f}", hi=f"{max(frac) * 100:.0f}")
        if est:
            txt += T("s4.speed.est", lo=f"{min(est):.1f}", hi=f"{max(est):.1f}")
    return txt + T("s4.speed.end")


# ---- 5. speed against accuracy -----------------------------------------------------------

def write_trade(doc, trade, configs, trade_skipped, has_profile, has_formats, ts):
    """Section 5: one point per scene and setting, error against wall and hardware time."""
    T, charts = doc.T, doc.charts
    rel = charts.relout
    extra = (T("s5.profile") if has_profile else "") + \
        (T("s5.formats") if has_formats else T("s5.noformats"))
    doc.para("s5", ts=ts, brute_m=f"{ts * ts * 51200 / 1e6:.0f}", extra=extra)
    if trade_skipped:
        doc.para("s5.skipped", list="; ".join(
            T("s5.skipped.one", scene=sc, label=label, mcycles=f"{est / 1e6:.0f}")
            for sc, label, est in trade_skipped))
    doc.t_head("tables.trade", ts=ts)
    for sc in SCENES:
        for key, label, _ in configs:
            d = trade.get((sc, key))
            if d:
                doc.t_row(f"| `{sc}` | {label} | {d['cycles']:,} | {fmt_ms(hw_s(d), 2)} ms | "
                          f"{d['wall_seconds']:.2f} | {fmt_pct(d['mismatch_vs_reference'])} |")
    doc.t_row("")
    doc.text(trade_text(doc, trade))
    # one series per setting; the point label is the scene
    dat = "# blocks per setting: scene wall_s hw_ms mismatch_pct\n"
    series = []
    for key, label, _ in configs:
        rows = [(sc, trade[(sc, key)]) for sc in SCENES if trade.get((sc, key))]
        if not rows:
            continue
        dat += f"# {label}\n" + "".join(
            f"{ABBREV[sc]} {d['wall_seconds']:.4f} {1000 * hw_s(d):.5f} "
            f"{100 * d['mismatch_vs_reference']:.4f}\n" for sc, d in rows) + "\n\n"
        series.append(label)
    # one point type and colour per setting (gnuplot's default colours repeat after 8)
    pts = [1, 2, 4, 6, 8, 10, 12, 14, 3, 5, 7, 9]
    cols = ["#9400d3", "#009e73", "#56b4e9", "#e69f00", "#f0e442", "#0072b2", "#e51e10",
            "#000000", "#cc79a7", "#8b4513", "#808080", "#2e8b57"]
    plots_w, plots_h = [], []
    for i, label in enumerate(series):
        style = f"pt {pts[i % len(pts)]} ps 1.6 lw 2 lc rgb '{cols[i % len(cols)]}'"
        plots_w.append(f"DAT index {i} using 2:4 with points {style} title '{label}'")
        if "cycle" not in label:   # cycle fidelity: the same cycles as fast, the same point
            plots_h.append(f"DAT index {i} using 3:4 with points {style} notitle")
    labels_w = [f"DAT index {i} using 2:4:1 with labels offset 1.2,0.6 notitle"
                for i in range(len(series))]
    labels_h = [f"DAT index {i} using 3:4:1 with labels offset 1.2,0.6 notitle"
                for i, label in enumerate(series) if "cycle" not in label]
    errs = [d["mismatch_vs_reference"] for d in trade.values() if d]
    ylog = bool(errs) and min(errs) > 0 and max(errs) / min(errs) > 5
    charts.chart("speed_accuracy", dat, f"""set terminal pngcairo size 1200,560 font 'DejaVu Sans,10' noenhanced
set output '{rel}/speed_accuracy.png'
set multiplot layout 1,2 title 'Speed against accuracy, {ts}x{ts} (labels: LA landscape-a, LB landscape-b, RS rainstorm, SP sphere, TM tm3-model)'
set logscale x
set grid
set ylabel 'pixels differing from the double reference (%{", log" if ylog else ""})'
{"set logscale y" if ylog else "set yrange [0:*]"}
set key top right font ',9'
set xlabel 'emulator: board wall time (s, log)'
plot {', '.join(plots_w + labels_w)}
set xlabel 'emulated hardware time (ms, log; cycle fidelity = fast, not repeated)'
plot {', '.join(plots_h + labels_h)}
unset multiplot
""")
    doc.chart("speed_accuracy", "speed against accuracy", [d["cmd"] for d in trade.values() if d])


def trade_text(doc, trade):
    """The findings of section 5; also the page's finding."""
    T = doc.T
    rows = []
    for sc in SCENES:
        p, e = trade.get((sc, "paper-fast")), trade.get((sc, "exact-fast"))
        b = trade.get((sc, "brute-fast"))
        if p and e:
            rows.append(f"| `{sc}` | {fmt_pct(p['mismatch_vs_reference'])} | "
                        f"{fmt_pct(e['mismatch_vs_reference'])} | {e['cycles'] / p['cycles']:.2f}× | "
                        + (f"{fmt_pct(b['mismatch_vs_reference'])} | {b['cycles'] / p['cycles']:.0f}× | "
                           f"{b['wall_seconds'] / p['wall_seconds']:.1f}× |" if b else "not run | | |"))
    if rows:
        doc.head("s5.rules")
        for r in rows:
            doc.row(r)
        doc.row("")
    txt = ""
    same = [sc for sc in SCENES if trade.get((sc, "exact-fast")) and trade.get((sc, "brute-fast"))]
    if same:
        eq = [sc for sc in same if trade[(sc, "exact-fast")]["mismatched_pixels"]
              == trade[(sc, "brute-fast")]["mismatched_pixels"]]
        if len(eq) == len(same):
            txt += T("s5.exact_is_brute")
        else:
            txt += T("s5.exact_not_brute", list=", ".join(f"`{sc}`" for sc in same if sc not in eq))
    fid = [(sc, k) for sc in SCENES for k in ("paper", "exact", "brute")
           if trade.get((sc, k + "-fast")) and trade.get((sc, k + "-cycle"))]
    r = []
    if fid:
        same_bits = all(trade[(sc, k + "-fast")]["cycles"] == trade[(sc, k + "-cycle")]["cycles"]
                        and trade[(sc, k + "-fast")]["mismatched_pixels"]
                        == trade[(sc, k + "-cycle")]["mismatched_pixels"] for sc, k in fid)
        r = [trade[(sc, k + "-cycle")]["wall_seconds"] / trade[(sc, k + "-fast")]["wall_seconds"]
             for sc, k in fid]
        txt += T("s5.fidelity", verdict=T("s5.fidelity.same" if same_bits else "s5.fidelity.differ"),
                 lo=f"{min(r):.1f}", hi=f"{max(r):.1f}", med=f"{statistics.median(r):.1f}")
    gain = [(sc, trade[(sc, "paper-fast")]["mismatch_vs_reference"]
             - trade[(sc, "exact-fast")]["mismatch_vs_reference"],
             trade[(sc, "exact-fast")]["cycles"] / trade[(sc, "paper-fast")]["cycles"])
            for sc in SCENES if trade.get((sc, "paper-fast")) and trade.get((sc, "exact-fast"))]
    if gain:
        best = max(gain, key=lambda g: g[1])
        worst = max(g[2] for g in gain)
        txt += T("s5.gain", saves=f"{100 * (1 - 1 / worst):.0f}", cost=f"{100 * best[1]:.2f}",
                 scene=best[0])
        if r:
            doc.finding("finding.trade", exact_cost=f"{100 * (worst - 1):.0f} %",
                        exact_gain=f"{100 * best[1]:.2f}", cyc_lo=f"{min(r):.1f}", cyc_hi=f"{max(r):.1f}")
    d8 = [(trade[(sc, "dir-8")], trade[(sc, "paper-fast")]) for sc in SCENES
          if trade.get((sc, "dir-8")) and trade.get((sc, "paper-fast"))]
    d16 = [(trade[(sc, "div-16")], trade[(sc, "paper-fast")]) for sc in SCENES
           if trade.get((sc, "div-16")) and trade.get((sc, "paper-fast"))]
    if d8:
        cost = [100 * (d["mismatch_vs_reference"] - p["mismatch_vs_reference"]) for d, p in d8]
        txt += T("s5.dir8", lo=f"{min(cost):.1f}", hi=f"{max(cost):.1f}")
        if d16:
            change = [100 * (d["cycles"] / p["cycles"] - 1) for d, p in d16]
            cost = [100 * (d["mismatch_vs_reference"] - p["mismatch_vs_reference"]) for d, p in d16]
            txt += T("s5.div16", c_lo=f"{min(change):+.1f}", c_hi=f"{max(change):+.1f}",
                     e_lo=f"{min(cost):+.2f}", e_hi=f"{max(cost):+.2f}")
        txt += "."
    return txt + "\n"


ABBREV = {"landscape-a": "LA", "landscape-b": "LB", "rainstorm": "RS", "sphere": "SP",
          "tm3-model": "TM"}


# ---- 5b. number formats ------------------------------------------------------------------

def write_formats(doc, fmts, fs):
    """Section 5b: the direction table on the page, the divider's in tables.md, a chart."""
    T, charts = doc.T, doc.charts
    rel = charts.relout
    doc.para("s5b", fs=fs)
    doc.t_head("tables.directions", fs=fs)
    doc.t_row("| scene | " + " | ".join(f"{b} bits" for b in DIR_BITS) + " | 16 bits (default) |")
    doc.t_row("|---|" + "---:|" * (len(DIR_BITS) + 1))
    for sc in SCENES:
        b0 = fmts.get((sc, "base"))
        if not b0:
            continue
        cells = []
        for b in DIR_BITS:
            d = fmts.get((sc, f"dir{b}"))
            cells.append(f"{fmt_pct(d['mismatch_vs_reference'])} ({d['cycles'] / b0['cycles']:.2f})"
                         if d else "—")
        doc.t_row(f"| `{sc}` | " + " | ".join(cells) + f" | {fmt_pct(b0['mismatch_vs_reference'])} |")
    doc.t_row("")
    doc.t_head("tables.divider", fs=fs)
    for sc in SCENES:
        b0 = fmts.get((sc, "base"))
        c31 = fmts.get((sc, "c1div31"))
        if not b0:
            continue
        for b in DIV_BITS + [31]:
            d = b0 if b == 31 else fmts.get((sc, f"div{b}"))
            if not d:
                continue
            c1 = fmts.get((sc, f"c1div{b}")) if b in (16, 31) else None
            one = f"{c1['cycles'] / c31['cycles']:.3f}" if c1 and c31 else ""
            doc.t_row(f"| `{sc}` | {b} | {d['depth_error_mean']:.2e} | {d['depth_error_max']:.2e} | "
                      f"{fmt_pct(d['mismatch_vs_reference'])} | {d['cycles']:,} | "
                      f"{d['cycles'] / b0['cycles']:.3f} | {one} |")
    doc.t_row("")
    formats_summary(doc, fmts)
    dat = "# per scene two blocks: dir bits mismatch_pct cycles_rel; div bits depth_err_mean cycles_rel cycles_rel_1ctrl\n"
    names = []
    for sc in SCENES:
        b0 = fmts.get((sc, "base"))
        if not b0:
            continue
        rows = [(b, fmts.get((sc, f"dir{b}"))) for b in DIR_BITS] + [(16, b0)]
        dat += f"# {sc} directions\n" + "".join(
            f"{b} {100 * d['mismatch_vs_reference']:.4f} {d['cycles'] / b0['cycles']:.5f}\n"
            for b, d in rows if d) + "\n\n"
        c31 = fmts.get((sc, "c1div31"))
        rows = [(b, fmts.get((sc, f"div{b}"))) for b in DIV_BITS] + [(31, b0)]
        out = []
        for b, d in rows:
            if not d:
                continue
            c1 = fmts.get((sc, f"c1div{b}")) if b in (16, 31) else None
            r1 = f"{c1['cycles'] / c31['cycles']:.5f}" if c1 and c31 else "NaN"
            out.append(f"{b} {d['depth_error_mean']:.6e} {d['cycles'] / b0['cycles']:.5f} {r1}\n")
        dat += f"# {sc} divider\n" + "".join(out) + "\n\n"
        names.append(sc)
    p1 = ", ".join(f"DAT index {2 * i} using 1:2 with linespoints lw 2 pt {i + 4} title '{sc}'"
                   for i, sc in enumerate(names))
    p2 = ", ".join(f"DAT index {2 * i + 1} using 1:2 with linespoints lw 2 pt {i + 4} title '{sc}'"
                   for i, sc in enumerate(names))
    p3 = ", ".join(f"DAT index {2 * i + 1} using 1:3 with linespoints lw 2 pt {i + 4} lc {i + 1} title '{ABBREV[sc]}, 2 controllers'"
                   for i, sc in enumerate(names))
    p3 += ", " + ", ".join(f"DAT index {2 * i + 1} using 1:4 with points ps 2 pt {i + 4} lc {i + 1} title '{ABBREV[sc]}, 1 controller'"
                           for i, sc in enumerate(names))
    charts.chart("number_formats", dat, f"""set terminal pngcairo size 1350,480 font 'DejaVu Sans,10' noenhanced
set output '{rel}/number_formats.png'
set multiplot layout 1,3 title 'Number formats, {fs}x{fs}, paper rule (one format changed at a time)'
set grid
set key top right font ',8'
set xlabel 'ray direction bits (--dir-bits)'
set ylabel 'pixels differing from the double reference (%)'
set xrange [3:17]
plot {p1}
set xlabel 'divider quotient bits (--div-bits)'
set ylabel 'mean relative depth error (log)'
set logscale y
set xrange [15:32]
plot {p2}
unset logscale y
set ylabel 'hardware time relative to the 31-bit divider'
set key bottom right font ',8'
plot {p3}
unset multiplot
""")
    doc.chart("number_formats", "number formats: accuracy and hardware time",
              [d["cmd"] for d in fmts.values() if d])


def saved(new, old):
    """'5.9 %', or 'none' when the change is below 0.05 % either way."""
    x = 100 * (1 - new / old)
    return "none" if abs(x) < 0.05 else f"{x:.1f} %"


def formats_summary(doc, fmts):
    """The findings of section 5b: one row per scene."""
    rows = []
    for sc in SCENES:
        b0 = fmts.get((sc, "base"))
        if not b0:
            continue
        ok = []  # the narrowest formats, coming down from 16, that keep the error near the default's
        for b in sorted(DIR_BITS, reverse=True):
            d = fmts.get((sc, f"dir{b}"))
            if not d or d["mismatch_vs_reference"] > 2 * b0["mismatch_vs_reference"] + 0.001:
                break
            ok.append(b)
        d16, c1a, c1b = fmts.get((sc, "div16")), fmts.get((sc, "c1div16")), fmts.get((sc, "c1div31"))
        div = "— | — | — | —"
        if d16:
            div = (f"{saved(d16['cycles'], b0['cycles'])} | "
                   f"{saved(c1a['cycles'], c1b['cycles']) if c1a and c1b else '—'} | "
                   f"{d16['depth_error_mean'] / b0['depth_error_mean']:.1f}× ({d16['depth_error_mean']:.1e}) | "
                   f"{d16['mismatched_pixels'] - b0['mismatched_pixels']:+d}")
        rows.append(f"| `{sc}` | {min(ok) if ok else 'none'} | {div} |")
    if rows:
        doc.head("s5b.summary")
        for r in rows:
            doc.row(r)
        doc.row("")


def bar_chart(title, ylabel, series):
    """A clustered bar chart's gnuplot script: one bar per series (columns 2, 3, ...)."""
    plots = [f"DAT using 2:xtic(1) title '{series[0]}'"] + [
        f"'' using {i + 3} title '{t}'" for i, t in enumerate(series[1:])]
    return (f"set title '{title}'\nset ylabel '{ylabel}'\n{HISTOGRAM}set key left top\n"
            "set yrange [0:*]\nplot " + ", \\\n     ".join(plots) + "\n")


def scatter_chart(title, ylabel, logy, scenes, templates):
    """A gnuplot script of points against board wall seconds (log x): each plot template
    once per scene, {sc} the scene's name, {lc} its colour."""
    plots = [t.format(sc=sc, lc=i + 1) for i, sc in enumerate(scenes) for t in templates]
    return (f"set title '{title}'\nset xlabel 'board wall seconds (log scale)'\n"
            f"set ylabel '{ylabel}'\nset logscale x\n" + ("set logscale y\n" if logy else "")
            + "set grid\nset key outside right\nplot " + ", ".join(plots) + "\n")


# ---- 5c. fidelity levels -----------------------------------------------------------------

def write_levels(doc, lv, fs, fmts):
    """Section 5c: wall time against timing error per fidelity level and quantum."""
    T, charts = doc.T, doc.charts
    doc.head("s5c", fs=fs)
    doc.t_head("tables.levels", fs=fs)
    differ = []
    dat = ("# scene level wall_seconds timing_error_percent placed (5c; untimed: no cycles, error column -1;"
           " placed 1: --placement one)\n")
    keys = ["exact"] + [f"q{q}" for q in QUANTA] + ["untimed", "one", "untimed-one"]
    for sc in SCENES:
        ex = lv.get((sc, "exact"))
        if not ex:
            continue
        for k in keys:
            d = lv.get((sc, k))
            if not d:
                continue
            name = {"exact": "exact (channel clocks)", "untimed": "untimed",
                    "one": "exact, chips in one process (`--placement one`)",
                    "untimed-one": "untimed, chips in one process"}.get(k, f"quantum {k[1:]}")
            same = "yes" if d.get("image_hash") == ex.get("image_hash") else "**no**"
            if same != "yes":
                differ.append(f"`{sc}` {name}")
            if d.get("cycles") is None:
                err_txt, cyc, e = "no cycles", "–", -1.0
            else:
                e = abs(d["cycles"] - ex["cycles"]) / ex["cycles"] * 100
                err_txt, cyc = f"{e:.2f} %", f"{d['cycles']:,}"
            late = d.get("late_messages")
            doc.t_row(f"| `{sc}` | {name} | {d['wall_seconds']:.3f} | "
                      f"{ex['wall_seconds'] / d['wall_seconds']:.2f}× | {cyc} | {err_txt} | "
                      f"{fmt_int(late) if late is not None else '–'} | {same} |")
            dat += f"{sc} {k} {d['wall_seconds']:.5f} {e:.4f} {int(k in ('one', 'untimed-one'))}\n"
    doc.t_row("")
    best, fastest, all_q = [], [], []   # all_q: (speed vs exact, timing error, quantum)
    for sc in SCENES:
        ex, un = lv.get((sc, "exact")), lv.get((sc, "untimed"))
        if not ex:
            continue
        qs = [(lv.get((sc, f"q{q}")), q) for q in QUANTA]
        ok = [(d["wall_seconds"], q) for d, q in qs if d and d.get("cycles") is not None
              and abs(d["cycles"] - ex["cycles"]) / ex["cycles"] <= 0.02]
        if un:
            best.append((sc, ex["wall_seconds"] / un["wall_seconds"],
                         min(ok)[1] if ok else None, ex["wall_seconds"] / min(ok)[0] if ok else None))
        qs = [(ex["wall_seconds"] / d["wall_seconds"], abs(d["cycles"] - ex["cycles"]) / ex["cycles"], q)
              for d, q in qs[1:] if d and d.get("cycles") is not None]
        if qs:
            fastest.append((sc, max(qs)))
            all_q += qs
    fastest = dict(fastest)
    for sc, u, q, x in best:
        f = fastest.get(sc)
        doc.row(f"| `{sc}` | {u:.1f}× | " + (f"{q} ({x:.2f}×)" if q else "none") + " | "
                + (f"{f[0]:.2f}× at {f[2]} ({f[1] * 100:,.0f} %)" if f else "—") + " |")
    doc.row("")
    if best:
        faster = [f"`{sc}` (quantum {q}, {x:.2f}×)" for sc, _, q, x in best if q and x > 1.1]
        if faster:
            verdict = T("s5c.verdict.some", list=", ".join(faster))
        else:
            quick = [(sp, e) for sp, e, _ in all_q if sp > 1.1]
            verdict = T("s5c.verdict.none", best=f"{max(sp for sp, _, _ in all_q):.2f}",
                        err=f"{100 * min(e for _, e in quick):,.0f}" if quick else "—")
        doc.para("s5c.findings", verdict=verdict)
    if differ:
        doc.para("s5c.notsame", list=", ".join(differ))
    else:
        doc.para("s5c.same")
    placed = [(lv[(sc, "exact")]["wall_seconds"] / lv[(sc, "one")]["wall_seconds"],
               lv[(sc, "untimed")]["wall_seconds"] / lv[(sc, "untimed-one")]["wall_seconds"])
              for sc in SCENES if all(lv.get((sc, k)) for k in ("exact", "one", "untimed", "untimed-one"))]
    if placed:
        doc.para("s5c.placed", lo=f"{min(p[0] for p in placed):.1f}", hi=f"{max(p[0] for p in placed):.1f}",
                 ulo=f"{min(p[1] for p in placed):.1f}", uhi=f"{max(p[1] for p in placed):.1f}")
    scen = [sc for sc in SCENES if lv.get((sc, "exact"))]
    charts.chart("fidelity_levels", dat, scatter_chart(
        f"Wall time against timing error per fidelity level ({fs}x{fs}; exact, untimed and placed runs plotted at 0.01 %)",
        "timing error vs the cycle-exact run, % (log scale)", True, scen,
        ["DAT using ($4 >= 0 && $5 == 0 && strcol(1) eq '{sc}' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) "
         "with linespoints lc {lc} pt 7 title '{sc}: exact and quanta'",
         "DAT using ($4 < 0 && $5 == 0 && strcol(1) eq '{sc}' ? $3 : 1/0):(0.01) with points lc {lc} pt 5 ps 1.6 "
         "title '{sc}: untimed (no cycles)'",
         "DAT using ($5 == 1 && strcol(1) eq '{sc}' ? $3 : 1/0):(0.01) with points lc {lc} pt 9 ps 1.8 "
         "title '{sc}: exact and untimed, chips in one process'"]))
    doc.chart("fidelity_levels", "wall time against timing error per fidelity level",
              [d["cmd"] for d in lv.values() if d])
    # image error against wall time: the levels (one image) and the number formats (5b, same size)
    dat2 = "# scene kind label wall_seconds image_error_percent (mismatch_vs_reference; 5c)\n"
    for sc in SCENES:
        for k in ["exact", "untimed"] + [f"q{q}" for q in (64, 1024)]:
            d = lv.get((sc, k))
            if d and d.get("mismatch_vs_reference") is not None:
                dat2 += f"{sc} level {k} {d['wall_seconds']:.5f} {d['mismatch_vs_reference'] * 100:.4f}\n"
        for k in [f"dir{b}" for b in DIR_BITS] + [f"div{b}" for b in DIV_BITS]:
            d = fmts.get((sc, k))
            if d and d.get("mismatch_vs_reference") is not None:
                dat2 += f"{sc} format {k} {d['wall_seconds']:.5f} {d['mismatch_vs_reference'] * 100:.4f}\n"
    charts.chart("levels_image_error", dat2, scatter_chart(
        f"Wall time against image error ({fs}x{fs}): fidelity levels keep the image, number formats change it",
        "pixels naming another triangle than the double reference, %", False, scen,
        [f"DAT using (strcol(1) eq '{{sc}}' && strcol(2) eq '{kind}' ? $4 : 1/0):5 with points lc {{lc}} "
         f"pt {pt} title '{{sc}}: {label}'"
         for kind, pt, label in (("level", "7 ps 1.3", "fidelity levels (one image)"),
                                 ("format", "4", "number formats (5b)"))]))
    doc.chart("levels_image_error", "wall time against image error: levels and number formats",
              [d["cmd"] for d in list(lv.values()) + list(fmts.values()) if d])


# ---- 6. enhanced -------------------------------------------------------------------------

def write_enhanced(doc, enh, table, res, pov_t):
    """Section 6: the enhanced profile against the paper's Table 2."""
    charts = doc.charts
    if not enh:
        doc.head("s6.skipped")
        for sc in SCENES:
            doc.row(f"| `{sc}` | {PAPER[sc][2] * 1000:.0f} ms | {PAPER[sc][4] * 1000:.0f} ms | "
                    f"{PAPER[sc][2] / PAPER[sc][4]:.1f} |")
        doc.row("")
        return
    doc.head("s6", res=res)
    for sc in SCENES:
        d, p = enh.get(sc), table[res].get(sc)
        if not d:
            doc.row(f"| `{sc}` | {PAPER[sc][4] * 1000:.0f} ms | failed | | | | | | |")
            continue
        tests = datapath_tests(d)
        doc.row(f"| `{sc}` | {PAPER[sc][4] * 1000:.0f} ms | {fmt_ms(hw_s(d), 2)} ms | "
                f"{fmt(ratio(hw_s(d), PAPER[sc][4]), 2)} | {fmt_ms(hw_s(p) and hw_s(p) / 12, 2)} ms | "
                f"{fmt(ratio(hw_s(p), hw_s(d)), 2)}× | "
                f"{fmt(ratio(p and p['cycles'], d['cycles']), 2)}× | "
                f"{tests / hw_s(d) / 1e6:.0f} M | {fmt_pct(d.get('datapath_utilization'), 1)} |")
    doc.row("")
    doc.text(enh_text(doc, enh, table, res, pov_t))
    dat = "# scene paper_ms ours_enh_ms ours_proto_div12_ms\n" + "".join(
        f"{sc} {PAPER[sc][4] * 1000:.1f} "
        f"{fmt_ms(hw_s(enh.get(sc)), 4).replace('—', 'NaN')} "
        f"{fmt_ms(hw_s(table[res].get(sc)) and hw_s(table[res].get(sc)) / 12, 4).replace('—', 'NaN')}\n"
        for sc in SCENES)
    charts.chart("enhanced", dat, bar_chart(
        f"Enhanced system: paper Table 2 against the emulated enhanced profile ({res}x{res})",
        "hardware time (ms)", ["paper Table 2 (projected)", "ours: --profile enhanced",
                               "ours: prototype / 12 (perfect scaling)"]))
    doc.chart("enhanced", "enhanced system times",
              [d["cmd"] for d in enh.values() if d] + [d["cmd"] for d in table[res].values() if d])


def enh_text(doc, enh, table, res, pov_t):
    """The findings of section 6; also the page's finding."""
    T = doc.T
    rows = [(sc, enh.get(sc), table[res].get(sc)) for sc in SCENES]
    rows = [(sc, e, p) for sc, e, p in rows if e and p]
    if not rows:
        return T("s6.failed") + "\n"
    crs = {sc: p["cycles"] / e["cycles"] for sc, e, p in rows}
    rate = {sc: datapath_tests(e) / hw_s(e) for sc, e, _ in rows}
    proto_rate = {sc: datapath_tests(p) / hw_s(p) for sc, _, p in rows}
    lo, hi = min(crs, key=crs.get), max(crs, key=crs.get)
    txt = T("s6.rate", lo=f"{crs[lo]:.2f}", lo_sc=lo, hi=f"{crs[hi]:.2f}", hi_sc=hi,
            r_lo=f"{min(rate.values()) / 1e6:.0f}", r_hi=f"{max(rate.values()) / 1e6:.0f}",
            p_lo=f"{min(proto_rate.values()) / 1e6:.0f}", p_hi=f"{max(proto_rate.values()) / 1e6:.0f}")
    doc.finding("finding.enhanced", lo=f"{crs[lo]:.2f}", hi=f"{crs[hi]:.2f}",
                rate_lo=f"{min(rate.values()) / 1e6:.0f}", rate_hi=f"{max(rate.values()) / 1e6:.0f}")
    short = [sc for sc in crs if crs[sc] < 5.7]
    if not short:
        txt += T("s6.all6")
    else:
        txt += T("s6.short", list=", ".join(f"`{sc}`" for sc in short))
        busy = {sc: (p.get("datapath_utilization"), e.get("datapath_utilization")) for sc, e, p in rows}
        rpr = {sc: ratio(p.get("isect_records"), p.get("isect_requests")) for sc, _, p in rows}
        if all(busy[sc][0] and busy[sc][1] and rpr[sc] and busy[sc][0] > busy[sc][1] for sc in short):
            txt += T("s6.short.busy",
                     busy=", ".join(f"`{sc}` {100 * busy[sc][0]:.0f} % → {100 * busy[sc][1]:.0f} %"
                                    for sc in short),
                     rpr=", ".join(f"{rpr[sc]:.0f}" for sc in short))
            rest = [sc for sc in crs if sc not in short]
            if rest:
                txt += T("s6.short.rest", rpr=scene_list([(sc, rpr[sc]) for sc in rest], "{:.0f}"),
                         span=span([crs[sc] for sc in rest], "{:.2f}"))
        else:
            txt += T("s6.short.unfed")
        txt += T("s6.short.end")
    t1 = {sc: ratio(hw_s(p), PAPER[sc][2]) for sc, _, p in rows}
    t2 = {sc: ratio(hw_s(e), PAPER[sc][4]) for sc, e, _ in rows}
    txt += T("s6.paper", t2=scene_list(t2.items(), "{:.2f}"), t1=", ".join(f"{v:.2f}" for v in t1.values()))
    t = pov_t.get(res, {})
    sp = [(sc, ratio(t[sc]["parse_cpu_s"] + t[sc]["trace_cpu_s"], hw_s(e))) for sc, e, _ in rows if t.get(sc)]
    if sp:
        txt += T("s6.pov", list=scene_list(sp, "{:.1f}×"))
    return txt + "\n"


# ---- 7. stability where methods fail (issue 14) ------------------------------------------

def stability_tables(tm3):
    """`tm3 stability`'s markdown tables (about a second: generated meshes traced on
    the host, no board, so not a point of the plan), or None if it failed."""
    try:
        p = subprocess.run([tm3, "stability"], capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired) as e:
        log(f"    tm3 stability: {e}")
        return None
    if p.returncode != 0:
        log(f"    tm3 stability: exit {p.returncode}: {p.stderr.strip()[:300]}")
        return None
    return {"md": p.stdout}


def write_stability(doc, runs, table, res, has_profile, tm3):
    """Section 7: the mismatch split of the default renders (their stats), what the
    crack-free compile costs on the five scenes, and the `tm3 stability` tables as-is."""
    sec = "7. stability"
    opts = (["--profile", "prototype"] if has_profile else []) + ["--traversal", "paper", "--controllers", "2"]
    doc.head("s7", res=res)
    for sc in SCENES:
        d = table[res].get(sc)
        if not d or d.get("tie_pixels") is None:
            doc.row(f"| `{sc}` | — | — | — | — | — | — | — | — | — | — |")
            continue
        doc.row(f"| `{sc}` | {d['mismatched_pixels']:,} | {d.get('hole_pixels', 0):,} | "
                f"{d.get('see_through_pixels', 0):,} | {d['silhouette_board_only_pixels']:,} + "
                f"{d['silhouette_reference_only_pixels']:,} | {d['tie_pixels']:,} | {d['real_error_pixels']:,} "
                f"({d['reference_nearer_pixels']:,}) | {fmt_pct(d['error_vs_reference'], 3)} | "
                f"{d['quantised_ray_mismatched_pixels']:,} ({d.get('quantised_ray_hole_pixels', 0):,}, "
                f"{d.get('quantised_ray_see_through_pixels', 0):,}, {d['quantised_ray_real_error_pixels']:,}) | "
                f"{d['ray_format_pixels']:,} | {'yes' if d['paper_rule_warning'] else 'no'} |")
    doc.row("")
    # the per-triangle rounding (the default until issue 25) against the default crack-free compile
    pt = {sc: runs.render(sec, sc, res, opts + ["--rounding", "per-triangle"]) for sc in SCENES}
    doc.t_head("tables.watertight", res=res)
    both = []

    def holes(x):
        return x.get("quantised_ray_hole_pixels", 0) + x.get("quantised_ray_see_through_pixels", 0)
    for sc in SCENES:
        e, d = table[res].get(sc), pt.get(sc)
        if not d or not e or d.get("split_vertices") is None or e.get("split_vertices") is None:
            doc.t_row(f"| `{sc}` | — | — | — | — | — | — | — |")
            continue
        both.append((d, e))
        doc.t_row(f"| `{sc}` | {d['split_vertices']:,} → {e['split_vertices']:,} | {e['snapped_vertices']:,} | "
                f"{e['unsnapped_triangles']:,} | {d['max_quant_error']:,.0f} → {e['max_quant_error']:,.0f} | "
                f"{d['depth_error_mean']:.3g} → {e['depth_error_mean']:.3g} | "
                f"{d.get('quantised_ray_hole_pixels', 0):,} + {d.get('quantised_ray_see_through_pixels', 0):,} → "
                f"{e.get('quantised_ray_hole_pixels', 0):,} + {e.get('quantised_ray_see_through_pixels', 0):,} | "
                f"{d['cycles']:,} → {e['cycles']:,} |")
    doc.t_row("")
    if both:
        def total(k, i):
            return f"{sum(x[i][k] for x in both):,}"
        doc.para("s7.watertight", res=res, split=total("split_vertices", 0),
                 split_wt=total("split_vertices", 1), snapped=total("snapped_vertices", 1),
                 unfit=total("unsnapped_triangles", 1), holes=f"{sum(holes(d) for d, _ in both):,}",
                 holes_wt=f"{sum(holes(e) for _, e in both):,}",
                 maxq=f"{max(d['max_quant_error'] for d, _ in both):,.0f}",
                 maxq_wt=f"{max(e['max_quant_error'] for _, e in both):,.0f}",
                 cycles=" to ".join(f"{f(100 * (e['cycles'] / d['cycles'] - 1) for d, e in both):+.1f}"
                                  for f in (min, max)) + " %")
    st = stability_tables(tm3)
    doc.para("s7.suite")
    doc.text(st["md"] if st else doc.T("s7.suite.failed") + "\n")


if __name__ == "__main__":
    main()
