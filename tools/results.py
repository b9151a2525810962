#!/usr/bin/env python3
"""tools/results.py: measures tm3rt against the paper and POV-Ray and writes
results.md with its charts in results/ (issue 6): docs/results.md when asked
(`make results-update`), else build/results/.

It starts no runs: it reads the JSON lines `tm3 sweep` wrote for the plan
docs/results/plan.json (`tm3 render` on the emulated board with its --stats JSON,
`tm3 export-pov --render --json` for POV-Ray 3.7), looking each run up by its
point. Then it writes the tables, one gnuplot script and data file per chart
(results/NAME.gp, NAME.dat), runs gnuplot on them, and puts the exact commands that
made each figure in the document. It uses only the Python standard library.
Without gnuplot it says so and leaves the charts out. `make results` runs the sweep
and then this; `make bench` does both after tm3-bench.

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
PROTO_HZ = 50e6            # the prototype's clock (paper §3)
ENH_HZ = 100e6             # the enhanced system's clock (paper §6)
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


# ---- gnuplot -------------------------------------------------------------------------

class Charts:
    def __init__(self, outdir, relout):
        self.outdir = outdir           # docs/results as the filesystem sees it
        self.relout = relout           # docs/results as the commands in the doc name it
        self.gnuplot = shutil.which("gnuplot")
        self.made = {}                 # name -> gnuplot command, or None if skipped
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

    def md(self, name, alt, sources):
        """The figure and the exact commands that made it, for the document."""
        cmd = self.made.get(name)
        srcs = "\n".join(c for c in sources if c)
        how = (f"<details><summary>commands that made this figure</summary>\n\n```\n"
               f"gnuplot {self.relout}/{name}.gp    # from the repository root\n"
               f"# its data, {self.relout}/{name}.dat, comes from (tools/results.py):\n"
               f"{srcs}\n```\n</details>\n")
        if cmd is None:
            why = ("gnuplot is not installed (`apt-get install gnuplot-nox`, or "
                   "`sh .ci/install-deps`)" if not self.gnuplot else "gnuplot failed")
            return (f"*(Chart `{name}.png` not drawn: {why}. Its data is in "
                    f"`{self.relout}/{name}.dat` and its script in `{self.relout}/{name}.gp`.)*\n\n"
                    + how)
        return f"![{alt}](results/{name}.png)\n\nChart: `{cmd}`.\n\n" + how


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
    outdir = os.path.join(args.out, "results")
    os.makedirs(outdir, exist_ok=True)
    P = QUICK if args.quick else FULL
    runs = Runs(args.runs)
    charts = Charts(outdir, outdir)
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

    # -- 5b. number formats: one sweep per format, the rest at the defaults -------------
    fmts = {}
    fs = P["formats"]
    if has_formats:
        base = proto + ["--traversal", "paper", "--fidelity", "fast"]
        for sc in SCENES:
            sect = f"5b. number formats at {fs}x{fs}"
            fmts[(sc, "base")] = runs.render(sect, sc, fs, base)
            for b in DIR_BITS:
                fmts[(sc, f"dir{b}")] = runs.render(sect, sc, fs, base + ["--dir-bits", str(b)])
            for b in DIV_BITS:
                fmts[(sc, f"div{b}")] = runs.render(sect, sc, fs, base + ["--div-bits", str(b)])
            for b in (16, 31):  # one controller: every leaf waits for its results
                fmts[(sc, f"c1div{b}")] = runs.render(sect, sc, fs,
                                                     base + ["--controllers", "1", "--div-bits", str(b)])
    else:
        log("results.py: this tm3 render has no --dir-bits/--div-bits: no number-format points")

    # -- 5c. fidelity levels: exact, temporal decoupling, untimed -----------------------
    levels = {}
    has_levels = has_option(tm3, "render", "--quantum") and has_option(tm3, "render", "untimed")
    if has_levels:
        base = proto + ["--traversal", "paper", "--fidelity", "fast"]
        for sc in SCENES:
            sect = f"5c. fidelity levels at {fs}x{fs}"
            levels[(sc, "exact")] = runs.render(sect, sc, fs, base)
            for q in QUANTA:
                levels[(sc, f"q{q}")] = runs.render(sect, sc, fs, base + ["--quantum", str(q)])
            levels[(sc, "untimed")] = runs.render(sect, sc, fs, proto + ["--traversal", "paper",
                                                                         "--fidelity", "untimed"])
    else:
        log("results.py: this tm3 render has no --quantum / --fidelity untimed: no fidelity-level points")

    total = time.monotonic() - t_start

    # ---- charts and the document ----------------------------------------------------
    write_doc(args, P, runs, charts, fit, fit_runs, res, big, table, enh, pov_t, pov_s,
              cmp_bp, trade, configs, trade_skipped, has_profile, povray, total,
              fmts, has_formats, levels, has_levels)
    for cmd in runs.unused():  # after the document: its sections look runs up too
        log(f"results.py: warning: a run in {args.runs} feeds no figure: {cmd}")
    log(f"results.py: wrote {os.path.join(args.out, 'results.md')} and "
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


def write_doc(args, P, runs, charts, fit, fit_runs, res, big, table, enh, pov_t, pov_s,
              cmp_bp, trade, configs, trade_skipped, has_profile, povray, total,
              fmts, has_formats, levels, has_levels):
    out = []
    w = out.append
    info = machine_info(args.tm3, povray)
    tm3 = args.tm3
    rel = charts.relout

    w("# Results: the emulated board against the paper and POV-Ray\n")
    w("*Generated by `tools/results.py` from the runs of `tm3 sweep` over the plan "
      f"`{args.plan}` (`make results-update`, or `make bench RESULTS_UPDATE=1`); "
      "do not edit by hand: rerun it.*\n")
    if args.quick:
        w("> **QUICK MODE** (`RESULTS_QUICK=1`): small sizes for development. The "
          f"\"paper resolution\" is fixed at {res}×{res} and the large size is {big}×{big}; "
          "these numbers are not the results.\n")
    w(f"Machine: {info['cores']} × {info['cpu']}, Linux {info['kernel']}; {info['pov']}; "
      f"{info['gnuplot']}; tree `{info['git']}`. "
      + f"Its {runs.distinct()[0]} runs (the plan `{args.plan}`) were made by `{args.sweep}`"
      + (f": **{(max(runs.ends) - min(runs.starts)) / 60:.1f} min** from the first run's start to "
         f"the last one's end; the runs' own wall times add up to {runs.distinct()[1] / 60:.1f} min, "
         f"their CPU time (each command with its board and chips) to {runs.distinct()[2] / 60:.1f} min. "
         if runs.starts else ". ")
      + (f"The machine's 1-minute load average when the runs started: {min(runs.loads):.1f}–"
         f"{max(runs.loads):.1f} (median {statistics.median(runs.loads):.1f}). " if runs.loads else "")
      + "**The machine is "
      "shared and noisy**: other sessions build and test on the same two cores, so every "
      "wall-clock figure (emulator speed, POV-Ray's own elapsed seconds) can be off by tens "
      "of per cent between runs. Emulated cycles, image errors and CPU-seconds are not "
      "affected: cycles and images are deterministic (same inputs, same bits and counts).\n")
    w("Board runs use the prototype settings unless a section says otherwise: "
      + ("`--profile prototype` (1 pipe, 3-cycle record reads, 50 MHz), " if has_profile else
         "the board's only profile (1 pipe, 3-cycle record reads, 50 MHz; this `tm3 render` "
         "has no `--profile` option yet), ")
      + "the bounding hierarchy with the paper's traversal rule and 2 controllers, FPGA 0 "
      "in fast fidelity (the same bits and cycles as the cycle-stepped model; "
      "tests/test_render_cmd.c checks that), 8 tiles. Hardware time is the jig's cycle "
      "counter ÷ the clock: `hw_seconds` of `tm3 render --stats` (docs/render.md).\n")

    # ---- 1. Table 1 -------------------------------------------------------------------
    w("## 1. Table 1 reproduced\n")
    w("### Which resolution did the paper use?\n")
    w("The paper gives times, not image sizes. Its eye rays are generated per pixel and the "
      "hierarchy is traced per ray group, so cycles grow about linearly with pixels. We "
      f"render `landscape-a` at {', '.join(f'{s}²' for s in P['fit'])}, fit "
      "`cycles = a + b · pixels` by least squares, and solve for the pixel count at which "
      "the time at 50 MHz is the paper's 0.29 s.\n")
    w("| size | pixels | cycles | cycles per pixel | hw time at 50 MHz | fit residual |")
    w("|---:|---:|---:|---:|---:|---:|")
    for s, d in fit_runs.items():
        if not d:
            w(f"| {s}² | {s * s:,} | failed | | | |")
            continue
        r = d["cycles"] - (fit["a"] + fit["b"] * s * s) if fit else None
        w(f"| {s}² | {s * s:,} | {d['cycles']:,} | {d['cycles'] / (s * s):.1f} | "
          f"{fmt_ms(hw_s(d))} ms | {fmt_pct(ratio(r, d['cycles']), 2)} |")
    w("")
    if fit:
        maxres = max(abs(d["cycles"] - (fit["a"] + fit["b"] * s * s)) / d["cycles"]
                     for s, d in fit_runs.items() if d)
        w(f"Fit: `cycles = {fit['a']:,.0f} + {fit['b']:.2f} · pixels`. The paper's 0.29 s is "
          f"{0.29 * PROTO_HZ:,.0f} cycles, reached at **{fit['pixels']:,.0f} pixels = "
          f"{fit['side_exact']:.1f}² → {fit['side']}×{fit['side']}**. The straight line fits the "
          f"measured sizes within {100 * maxres:.2f} %. Its positive intercept takes up the "
          "slow fall of cycles per pixel with size (at a higher resolution the three rays of "
          "a group are closer together and share more of their traversal) and the per-tile "
          "fill and drain. What the fit predicts for landscape-a at common sizes:\n")
        w("| size | pixels | predicted landscape-a time |")
        w("|---|---:|---:|")
        for (ww, hh) in [(256, 256), (320, 240), (320, 320), (400, 300), (512, 384),
                         (512, 512), (640, 480)]:
            t = (fit["a"] + fit["b"] * ww * hh) / PROTO_HZ
            w(f"| {ww}×{hh} | {ww * hh:,} | {1000 * t:.0f} ms |")
        w("")
        pred = lambda ww, hh: (fit["a"] + fit["b"] * ww * hh) / PROTO_HZ
        common = min([(256, 256), (320, 240), (320, 320), (400, 300), (512, 384), (512, 512),
                      (640, 480)], key=lambda s: abs(pred(*s) - 0.29))
        w(f"So we take **{res}×{res}** as the paper's resolution"
          + (" (quick mode overrides it with a small size)" if args.quick else "")
          + f". Of the usual sizes of 2003, {common[0]}×{common[1]} comes closest "
          f"({1000 * pred(*common):.0f} ms); the paper does not say which it used, and the "
          "fit only says that about "
          f"{fit['pixels'] / 1000:.0f}k pixels make our landscape-a take 0.29 s. "
          "This rests on our reconstruction of the scenes "
          "(docs/scenes.md) and of the hierarchy, so it is an estimate of the size, not a "
          "fact about the paper. The check is whether the *other* scenes then land where "
          "the paper's did.\n")
        if fit.get("plan_differs"):
            w(f"**Note: the fit now gives {fit['side']}×{fit['side']}, but the plan's runs are at "
              f"{res}×{res}: the plan (`{args.plan}`) and `FULL['plan_res']` in tools/results.py "
              "should be changed to the fit's size and the results made again.**\n")
    fig_fit = "fit_resolution"
    if fit:
        dat = "# pixels cycles hw_ms\n" + "".join(
            f"{s * s} {d['cycles']} {1000 * hw_s(d):.4f}\n" for s, d in fit_runs.items() if d)
        charts.chart(fig_fit, dat, f"""set title 'landscape-a: hardware time at 50 MHz against image size (prototype, paper rule, 2 controllers)'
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
        w(charts.md(fig_fit, "landscape-a hardware time against pixels, with the fit",
                    [d["cmd"] for d in fit_runs.values() if d]))

    w(f"### Hardware time per scene at {res}×{res} and {big}×{big}\n")
    w(f"| scene | triangles | paper prototype | ours {res}² | ours ÷ paper | ours {big}² | "
      f"cycles {res}² | datapath busy | mismatch vs ref {res}² |")
    w("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for sc in SCENES:
        d, e = table[res].get(sc), table[big].get(sc)
        pp = PAPER[sc][2]
        w(f"| `{sc}` | {PAPER[sc][0]:,} | {pp * 1000:.0f} ms | {fmt_ms(hw_s(d))} ms | "
          f"{fmt(ratio(hw_s(d), pp), 2)} | {fmt_ms(hw_s(e))} ms | "
          f"{fmt_int(d and d['cycles'])} | {fmt_pct(d and d.get('datapath_utilization'), 1)} | "
          f"{fmt_pct(d and d.get('mismatch_vs_reference'))} |")
    w("")
    w(f"**Where the cycles go** ({res}², from the same runs). FPGA 0 reads one 184-bit record "
      "per 3 cycles and tests it against the group's 3 rays, so cycles = 3 · records ÷ "
      "datapath busy. A record is a triangle or one of the 6 quads of a bounding box "
      "(docs/hierarchy.md); the box share is 6 · `node_tests` ÷ (`triangle_tests` + "
      "6 · `node_tests`), both counted per ray slot. A request is one node's child boxes or "
      "one leaf's triangles for a ray group (`isect_requests`).\n")
    w("| scene | hit pixels | cycles per pixel | records per pixel | of them box quads | "
      "records per request | triangle tests per ray | box tests per ray | datapath busy |")
    w("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for sc in SCENES:
        d = table[res].get(sc)
        if not d:
            continue
        px = d["pixels"]
        tt, nt = d.get("triangle_tests") or 0, d.get("node_tests") or 0
        w(f"| `{sc}` | {fmt_pct(d['hit_pixels'] / px, 1)} | {d['cycles'] / px:.1f} | "
          f"{fmt(ratio(d.get('isect_records'), px), 1)} | {fmt_pct(ratio(6 * nt, tt + 6 * nt), 1)} | "
          f"{fmt(ratio(d.get('isect_records'), d.get('isect_requests')), 1)} | {tt / px:.1f} | {nt / px:.1f} | {fmt_pct(d.get('datapath_utilization'), 1)} |")
    w("")
    w("### The pattern across scenes (normalised to landscape-a)\n")
    base_p = PAPER["landscape-a"][2]
    base_r = hw_s(table[res].get("landscape-a"))
    base_b = hw_s(table[big].get("landscape-a"))
    w(f"| scene | paper | ours {res}² | ours {big}² | ours {res}² ÷ paper |")
    w("|---|---:|---:|---:|---:|")
    pat = {}
    for sc in SCENES:
        p = PAPER[sc][2] / base_p
        r = ratio(hw_s(table[res].get(sc)), base_r)
        b = ratio(hw_s(table[big].get(sc)), base_b)
        pat[sc] = (p, r, b)
        w(f"| `{sc}` | {p:.2f} | {fmt(r, 2)} | {fmt(b, 2)} | {fmt(ratio(r, p), 2)} |")
    w("")
    w(pattern_text(pat, table, res, big))
    dat = "# scene paper ours_res ours_big\n" + "".join(
        f"{sc} {pat[sc][0]:.4f} {pat[sc][1] if pat[sc][1] is not None else 'NaN'} "
        f"{pat[sc][2] if pat[sc][2] is not None else 'NaN'}\n" for sc in SCENES)
    charts.chart("pattern", dat, f"""set title 'Hardware time per scene, normalised to landscape-a (prototype, 50 MHz)'
set ylabel 'time / landscape-a time'
{HISTOGRAM}set key left top
set yrange [0:*]
plot DAT using 2:xtic(1) title 'paper Table 1', \\
     '' using 3 title 'ours {res}x{res}', \\
     '' using 4 title 'ours {big}x{big}'
""")
    t1_cmds = [d["cmd"] for size in (res, big) for d in table[size].values() if d]
    w(charts.md("pattern", "hardware time per scene normalised to landscape-a, paper and ours",
                t1_cmds))
    dat = "# scene paper_ms ours_res_ms ours_big_ms\n" + "".join(
        f"{sc} {PAPER[sc][2] * 1000:.1f} {fmt_ms(hw_s(table[res].get(sc)), 3).replace('—', 'NaN')} "
        f"{fmt_ms(hw_s(table[big].get(sc)), 3).replace('—', 'NaN')}\n" for sc in SCENES)
    charts.chart("table1", dat, f"""set title 'Table 1: prototype hardware time at 50 MHz, paper and emulated'
set ylabel 'hardware time (ms)'
{HISTOGRAM}set key left top
set yrange [0:*]
plot DAT using 2:xtic(1) title 'paper (resolution not stated)', \\
     '' using 3 title 'ours {res}x{res}', \\
     '' using 4 title 'ours {big}x{big}'
""")
    w(charts.md("table1", "Table 1: paper and emulated hardware times", t1_cmds))
    w(f"The {res}² and {big}² board runs also write the board's PNG, used in section 3.\n")

    # ---- 2. POV-Ray -------------------------------------------------------------------
    w("## 2. POV-Ray 3.7 on the same scenes and cameras\n")
    if not povray:
        w("*Skipped: povray is not installed (`sh .ci/install-deps`).*\n")
    else:
        w("`tm3 export-pov SCENE -W N -H N -o S.pov --render S.png --json` writes the scene as "
          "one `mesh2` with the board's camera (docs/povray.md) and runs "
          "`povray +Q0 -A +WT1 -D -V +FN File_Gamma=1.0`: lowest quality (the paper's "
          "\"lowest quality setting\", \"no textures\"), no antialiasing, one thread. "
          "POV-Ray is timed by its own figures: **parse + trace CPU-seconds** (parse "
          "includes building the mesh's own bounding tree; bounding was 0.000 s), and the "
          "process CPU time (which adds start-up and writing the PNG). Wall time is not used: "
          "it carries about 0.65 s of idle waiting per run here (docs/povray.md). "
          f"Each figure is the median of {P['pov_reps']} runs (by parse + trace CPU).\n")
        for size in (res, big):
            w(f"**{size}×{size}**\n")
            w("| scene | parse CPU s | trace CPU s | parse + trace (min … max) | process CPU s | "
              "wall s | board (emulated) | speedup today | trace only | paper 2003 speedup |")
            w("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
            for sc in SCENES:
                t = pov_t[size].get(sc)
                d = table[size].get(sc)
                if not t:
                    w(f"| `{sc}` | failed | | | | | | | | {PAPER[sc][3]}× |")
                    continue
                pt = t["parse_cpu_s"] + t["trace_cpu_s"]
                sp = ratio(pt, hw_s(d))
                w(f"| `{sc}` | {t['parse_cpu_s']:.3f} | {t['trace_cpu_s']:.3f} | {pt:.3f} "
                  f"({t['pt_min']:.3f} … {t['pt_max']:.3f}) | {t['cpu_med']:.3f} | "
                  f"{t['wall_med']:.2f} | {fmt_ms(hw_s(d))} ms | "
                  f"{fmt(sp, 2)}× | {fmt(ratio(t['trace_cpu_s'], hw_s(d)), 2)}× | "
                  f"{PAPER[sc][3]}× |")
            w("")
        w("*Speedup* is POV-Ray's time ÷ the emulated prototype's time, as the paper's "
          "\"Performance Increase\" column is (POV-Ray 3.1 on a 2 GHz Pentium 4 ÷ the "
          "prototype at 50 MHz). Today's is POV-Ray 3.7's parse + trace CPU-seconds on one "
          "core of this machine ÷ our board's time at the same resolution; *trace only* leaves "
          "out parsing (and so the building of POV-Ray's mesh tree, which our host does "
          "before the board's clock starts). POV-Ray reports its times in milliseconds, so "
          "the small scenes' figures carry ±1 ms.\n")
        w(pov_text(pov_t, table, res, big))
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
        w(charts.md("speedup", "speedup of the hardware over POV-Ray, 2003 and today",
                    [c for size in (res, big) for t in pov_t[size].values() for c in t["cmds"]]
                    + t1_cmds))

    # ---- 3. accuracy ------------------------------------------------------------------
    w("## 3. Accuracy against POV-Ray and the double-precision reference\n")
    w("Three pairs, pixel by pixel, on the images of sections 1 and 2 (same scenes, cameras "
      "and sizes; board runs with the paper's traversal rule):\n\n"
      "- **POV-Ray ↔ reference (hit/miss)**: `tm3 export-pov --silhouette --render --json` "
      "renders every triangle white on black and compares POV-Ray's mask with our "
      "double-precision reference tracer (`reftrace_view`, docs/reference.md): its "
      "`disagree` count.\n"
      "- **board ↔ POV-Ray (hit/miss)**: this script reads the board's PNG (`tm3 render -o`; "
      "a pixel is a miss iff it has the background colour #1e2430) and POV-Ray's "
      "silhouette PNG (a hit iff a channel ≥ 128) and counts pixels that differ. The "
      "board mask is checked against the `hit_pixels` count of the board's stats (column "
      "\"mask check\").\n"
      "- **board ↔ reference (triangle id)**: `mismatch_vs_reference` of the board's stats: "
      "pixels whose triangle (or miss) differs from the reference's. This is stricter than "
      "hit/miss: a neighbouring triangle counts.\n")
    for size in (res, big):
        w(f"**{size}×{size}** ({size * size:,} pixels)\n")
        w("| scene | POV-Ray ↔ ref, hit/miss | board ↔ POV-Ray, hit/miss (board-only / "
          "POV-only) | mask check | board ↔ ref, triangle id |")
        w("|---|---:|---:|---|---:|")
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
            w(f"| `{sc}` | {a} | {b} | {chk} | {m} |")
        w("")
    w(accuracy_text(pov_s, cmp_bp, table, res, big))

    # ---- 4. emulator speed ------------------------------------------------------------
    w("## 4. Emulator speed\n")
    w("From the runs of section 1 (fast fidelity, embedded board, 4 chip processes plus the "
      "host on 2 cores). *Board wall* is `wall_seconds` (upload, runs, read-back); *command* "
      "is the whole `tm3 render` process (scene build, compile, reference, image); *CPU* is "
      "the user + system time of that command and all its processes (board and chips), "
      "which the load of other sessions disturbs less than wall time; *context switches* are "
      "those of all its processes. Emulated cycles per host second = cycles ÷ board wall; "
      "real-time factor = that ÷ 50 MHz (1 would be as fast as the real prototype). "
      "*Steps per request*: synchronisation steps of all chips (`sync_steps`) per request "
      "to the intersection unit.\n")
    w("| scene | size | cycles | board wall s | command s | CPU s | cycles per host s | "
      "cycles per CPU-s | real-time factor | context switches | steps per request |")
    w("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    speed = {}
    for size in (res, big):
        for sc in SCENES:
            d = table[size].get(sc)
            if not d:
                continue
            cps = d["cycles"] / d["wall_seconds"]
            speed[(sc, size)] = cps
            cpu = d.get("cpu_all")
            spr = d.get("sync_steps_per_request")
            csw = d.get("csw_all")
            w(f"| `{sc}` | {size}² | {d['cycles']:,} | {d['wall_seconds']:.2f} | "
              f"{d['elapsed']:.2f} | {fmt(cpu, 2)} | {cps / 1e6:.2f} M | "
              f"{fmt(ratio(d['cycles'], cpu) and ratio(d['cycles'], cpu) / 1e6, 2)} M | "
              f"{cps / PROTO_HZ:.3f} | {fmt_int(csw) if csw is not None else '–'} | "
              f"{fmt(spr, 2) if spr is not None else '–'} |")
    w("")
    cyc = [(k, trade.get((k[0], 'paper-cycle')), trade.get((k[0], 'paper-fast')))
           for k in [(sc, ts) for sc in SCENES for ts in [P['tradeoff']]]]
    w(f"Cycle-stepped against fast fidelity (section 5's runs, {P['tradeoff']}²): "
      + "; ".join(f"`{k[0]}` {c['cycles'] / c['wall_seconds'] / 1e6:.2f} M vs "
                  f"{f['cycles'] / f['wall_seconds'] / 1e6:.2f} M cycles/s"
                  for k, c, f in cyc if c and f) + ". "
      + speed_text(table, trade, res, big, P) + "\n")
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
    w(charts.md("emulator_speed", "emulated cycles per host second per scene", t1_cmds))
    bench_md = os.path.join(charts.outdir, "bench_render.md")
    bench_dat = os.path.join(charts.outdir, "bench_render.dat")
    if os.path.exists(bench_md) and os.path.exists(bench_dat):
        with open(bench_md) as f:
            bench_table = f.read()
        with open(bench_dat) as f:
            rtf_dat = f.read()
        w("### Before and after: the window barrier against per-link channel clocks\n")
        w("`make bench` (its `render` section, tests/bench_render.c) renders each scene at 256² "
          "and 512² with this build and with the last build whose chips met at a barrier every "
          "window (commit 171beb8, exported and built by `make bench`), back to back, fast "
          "fidelity, no reference. Same cycles and image in both (the bench checks the "
          "cycles; `answers_unchanged` in `make test` checks 38 configurations bit for bit). "
          "Its last run, as it printed it:\n")
        w(bench_table)
        charts.chart("emulator_rtf", rtf_dat, f"""set title 'Real-time factor per scene: emulated seconds per wall second (1 = as fast as the prototype)'
set ylabel 'real-time factor (log scale)'
{HISTOGRAM}set key left top
set logscale y
set yrange [0.005:2]
plot DAT using 2:xtic(1) title 'barrier, 256x256', '' using 3 title 'channel clocks, 256x256', '' using 4 title 'barrier, 512x512', '' using 5 title 'channel clocks, 512x512'
""")
        w(charts.md("emulator_rtf", "real-time factor per scene, before and after",
                    ["make bench    # tm3-bench render --before build/before/build --render-dat docs/results/bench_render.dat"]))
    usb_md = os.path.join(charts.outdir, "bench_usb.md")
    if os.path.exists(usb_md):
        with open(usb_md) as f:
            usb_table = f.read()
        w("### The host link over USB and over the socket\n")
        w("`make bench` (its `usb` section, tests/bench_usb.c) reaches one standing board over its "
          "UNIX socket and over the USB binding (docs/protocol.md §10: libusb in the host, "
          "`tm3-usbdev` presenting the board as USB device 1d50:6140 under umockdev), side by side in "
          "one run, each from a process of its own. On USB every frame is a bulk transfer that "
          "umockdev carries between processes as several socket messages, and a DMA also moves the "
          "window bytes (a WINDOW_SEEK control request and one bulk transfer); on the socket the "
          "window is shared memory. Its last run, as it printed it:\n")
        w(usb_table)

    # ---- 5. speed against accuracy ------------------------------------------------------
    ts = P["tradeoff"]
    w("## 5. Speed against accuracy\n")
    w(f"Every option of `tm3 render` that trades speed for accuracy, as one point per scene "
      f"and setting, at **{ts}×{ts}** (small, because brute force over 51,200 triangles costs "
      f"about pixels × triangles cycles: {ts * ts * 51200 / 1e6:.0f} M for a landscape here). "
      "Error is `mismatch_vs_reference` (triangle id per pixel against the double reference). "
      "Speed is shown twice: the emulator's board wall time (what the option costs us) and "
      "the emulated hardware time (what it would cost the hardware).\n\n"
      "- **traversal** `paper` (a ray stops in the first leaf it hits) against `exact` "
      "(nearest hit): hardware time against image error.\n"
      "- **fidelity** `cycle` (cycle-stepped pipeline) against `fast` (timed by formula): "
      "the same bits and cycles, so only wall time moves — a check, not a trade.\n"
      "- **hierarchy** `off` (brute force): the exact nearest hit over every triangle; its "
      "error is the fixed-point error alone.\n"
      + ("- **profile** `enhanced`: the same arithmetic and rule, less hardware time.\n"
         if has_profile else "")
      + ("- **number formats**: `--dir-bits 8` (eye-ray directions with 8 significant bits "
         "instead of 16) and `--div-bits 16` (a 16-step divider: t as Q15.1 instead of "
         "Q15.16, u and v Q1.15) as two points here; section 5b sweeps both. The 28-bit "
         "world and 16-bit vertex offsets stay fixed: they are the SRAM record format.\n"
         if has_formats else
         "- **Number formats**: this `tm3 render` has no `--dir-bits`/`--div-bits`, so there "
         "is no point for them.\n"))
    if trade_skipped:
        w("Not run (too slow for this budget): " + "; ".join(
            f"`{sc}` {label} (≈ {est / 1e6:.0f} M cycles)" for sc, label, est in trade_skipped)
          + ".\n")
    w("| scene | setting | cycles | hw time | board wall s | mismatch vs ref |")
    w("|---|---|---:|---:|---:|---:|")
    for sc in SCENES:
        for key, label, _ in configs:
            d = trade.get((sc, key))
            if not d:
                continue
            w(f"| `{sc}` | {label} | {d['cycles']:,} | {fmt_ms(hw_s(d), 2)} ms | "
              f"{d['wall_seconds']:.2f} | {fmt_pct(d['mismatch_vs_reference'])} |")
    w("")
    w(trade_text(trade, ts))
    # one series per setting; the point label is the scene
    abbrev = {"landscape-a": "LA", "landscape-b": "LB", "rainstorm": "RS", "sphere": "SP",
              "tm3-model": "TM"}
    dat = "# blocks per setting: scene wall_s hw_ms mismatch_pct\n"
    series = []
    for key, label, _ in configs:
        rows = [(sc, trade[(sc, key)]) for sc in SCENES if trade.get((sc, key))]
        if not rows:
            continue
        dat += f"# {label}\n" + "".join(
            f"{abbrev[sc]} {d['wall_seconds']:.4f} {1000 * hw_s(d):.5f} "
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
    w(charts.md("speed_accuracy", "speed against accuracy",
                [d["cmd"] for d in trade.values() if d]))

    # ---- 5b. number formats -------------------------------------------------------------
    if has_formats:
        write_formats(w, charts, fmts, P["formats"])

    # ---- 5c. fidelity levels ------------------------------------------------------------
    if has_levels:
        write_levels(w, charts, levels, P["formats"], fmts if has_formats else {})

    # ---- 6. enhanced --------------------------------------------------------------------
    w("## 6. The enhanced system (paper §6–7, Table 2)\n")
    if not has_profile:
        w("**Skipped: this build's `tm3 render` has no `--profile` option** (the enhanced "
          "board profile: 2 pipes, 1-cycle record reads, 6 controllers, 100 MHz, "
          "docs/architecture.md \"Board profiles\"). Rerun `make results` once it exists; "
          "this section then fills in by itself.\n")
        w("The paper's projection for reference (Table 2; each is Table 1 ÷ 12, the factor "
          "of §7: twice the clock × six datapaths):\n")
        w("| scene | paper prototype | paper Table 2 | ratio |")
        w("|---|---:|---:|---:|")
        for sc in SCENES:
            w(f"| `{sc}` | {PAPER[sc][2] * 1000:.0f} ms | {PAPER[sc][4] * 1000:.0f} ms | "
              f"{PAPER[sc][2] / PAPER[sc][4]:.1f} |")
        w("")
    else:
        w(f"`tm3 render SCENE -W {res} -H {res} --profile enhanced --traversal paper`: two "
          "pipes (memory banks) with 1-cycle record reads (three datapaths each), six "
          "controllers, 100 MHz (`clock_hz` of the stats), at the resolution of section 1. "
          "The paper's Table 2 is its Table 1 ÷ 12 for every scene, the factor of §7 "
          "(2 × clock, 6 datapaths): a projection that assumes the six datapaths stay as "
          "busy as the prototype's one, i.e. 600 M tests/s. *Tests per s* counts what the "
          "datapaths test: `triangle_tests` + 6 · `node_tests` (a box is 6 quads, each a "
          "ray test), per emulated second; the prototype's peak is 50 M.\n")
        w(f"| scene | paper Table 2 | ours enhanced | ours ÷ paper | our prototype ÷ 12 | "
          "speedup over our prototype (time) | cycles ratio | tests per s | datapath busy |")
        w("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for sc in SCENES:
            d, p = enh.get(sc), table[res].get(sc)
            if not d:
                w(f"| `{sc}` | {PAPER[sc][4] * 1000:.0f} ms | failed | | | | | | |")
                continue
            tests = datapath_tests(d)
            w(f"| `{sc}` | {PAPER[sc][4] * 1000:.0f} ms | {fmt_ms(hw_s(d), 2)} ms | "
              f"{fmt(ratio(hw_s(d), PAPER[sc][4]), 2)} | {fmt_ms(hw_s(p) and hw_s(p) / 12, 2)} ms | "
              f"{fmt(ratio(hw_s(p), hw_s(d)), 2)}× | "
              f"{fmt(ratio(p and p['cycles'], d['cycles']), 2)}× | "
              f"{tests / hw_s(d) / 1e6:.0f} M | {fmt_pct(d.get('datapath_utilization'), 1)} |")
        w("")
        w(enh_text(enh, table, res, pov_t))
        dat = "# scene paper_ms ours_enh_ms ours_proto_div12_ms\n" + "".join(
            f"{sc} {PAPER[sc][4] * 1000:.1f} "
            f"{fmt_ms(hw_s(enh.get(sc)), 4).replace('—', 'NaN')} "
            f"{fmt_ms(hw_s(table[res].get(sc)) and hw_s(table[res].get(sc)) / 12, 4).replace('—', 'NaN')}\n"
            for sc in SCENES)
        charts.chart("enhanced", dat, f"""set title 'Enhanced system: paper Table 2 against the emulated enhanced profile ({res}x{res})'
set ylabel 'hardware time (ms)'
{HISTOGRAM}set key left top
set yrange [0:*]
plot DAT using 2:xtic(1) title 'paper Table 2 (projected)', \\
     '' using 3 title 'ours: --profile enhanced', \\
     '' using 4 title 'ours: prototype / 12 (perfect scaling)'
""")
        w(charts.md("enhanced", "enhanced system times",
                    [d["cmd"] for d in enh.values() if d]
                    + [d["cmd"] for d in table[res].values() if d]))

    # ---- 7. stability (issue 14) ----------------------------------------------------------
    write_stability(w, runs, table, res, has_profile, tm3)

    # ---- commands -----------------------------------------------------------------------
    w("## How this was made\n")
    w(f"`make results` (`make results-update` for docs/), from the repository root: "
      f"`{args.sweep}` ran every point of the plan `{args.plan}` (which also names the "
      "figures each sweep feeds), then "
      f"`python3 tools/results.py --tm3 {tm3} --runs {args.runs}{' --quick' if args.quick else ''}` "
      "read the runs' JSON lines and wrote this. These are the commands it used (grouped by "
      "section, in order within each); "
      f"each run's `--stats` JSON is in its line of `{args.runs}`, its images and .pov files in "
      f"the sweep's files directory, and every number above with its command is in "
      f"`{rel}/runs.json`. Each chart is `gnuplot {rel}/NAME.gp` over `{rel}/NAME.dat`.\n")
    timing = os.path.join(charts.outdir, "sweep_timing.md")
    if os.path.exists(timing):
        with open(timing) as f:
            w(f.read())
        w(f"*(`{rel}/sweep_timing.md`, written by `tools/sweep_timing.py` from the JSON lines of "
          "those sweeps; docs/sweep.md.)*\n")
    w("<details><summary>all commands</summary>\n\n```")
    sections = []
    for section, _ in runs.commands:
        if section not in sections:
            sections.append(section)
    for section in sections:
        w(f"# {section}")
        for sec, cmd in runs.commands:
            if sec == section:
                w(cmd)
    w("```\n</details>\n")
    if runs.failures or charts.errors:
        w("### Failures in this run\n")
        for cmd, msg in runs.failures:
            w(f"- `{cmd}`: {msg}")
        for name, msg in charts.errors:
            w(f"- gnuplot on `{name}`: {msg}")
        w("")

    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "results.md")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(out))
    os.replace(path + ".tmp", path)
    dump = dict(quick=args.quick, resolution=res, big=big, fit=fit, machine=info,
                total_seconds=total, sweep=args.sweep, plan=args.plan,
                table={str(k): v for k, v in table.items()},
                enhanced=enh, pov_timing={str(k): v for k, v in pov_t.items()},
                pov_silhouette={str(k): v for k, v in pov_s.items()},
                board_vs_pov={str(k): v for k, v in cmp_bp.items()},
                tradeoff={f"{k[0]} {k[1]}": v for k, v in trade.items()},
                formats={f"{k[0]} {k[1]}": v for k, v in fmts.items()},
                failures=runs.failures)
    with open(os.path.join(charts.outdir, "runs.json"), "w") as f:
        json.dump(dump, f, indent=1, sort_keys=True)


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


def write_stability(w, runs, table, res, has_profile, tm3):
    """Section 7: the mismatch split of the default renders (their stats), what the
    crack-free compile costs on the five scenes, and the `tm3 stability` tables."""
    sec = "7. stability"
    opts = (["--profile", "prototype"] if has_profile else []) + ["--traversal", "paper", "--controllers", "2"]
    w("## 7. Stability where methods fail\n")
    w(f"**What the mismatch is** ({res}×{res}, the renders of section 1; `tm3 render --stats`, "
      "docs/render.md \"Error figures\"): silhouette = hit on the board only (the reference's "
      "holes) + in the reference only (the board's); ties = another triangle at the same depth "
      "within the formats' resolution (not an error); real = another triangle at another depth "
      "(in brackets: the reference's hit nearer). \"Along the board's rays\" is the same split "
      "against the double reference traced along the board's own quantised eye rays, so what "
      "remains there is arithmetic, vertex quantisation and the traversal rule; \"ray format\" "
      "counts the pixels the eye-ray format alone changes.\n")
    w("| scene | mismatched | silhouette | ties | real (ref. nearer) | error without ties | "
      "along the board's rays: mismatched (real) | ray format | paper-rule warning |")
    w("|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for sc in SCENES:
        d = table[res].get(sc)
        if not d or d.get("tie_pixels") is None:
            w(f"| `{sc}` | — | — | — | — | — | — | — | — |")
            continue
        w(f"| `{sc}` | {d['mismatched_pixels']:,} | {d['silhouette_board_only_pixels']:,} + "
          f"{d['silhouette_reference_only_pixels']:,} | {d['tie_pixels']:,} | {d['real_error_pixels']:,} "
          f"({d['reference_nearer_pixels']:,}) | {fmt_pct(d['error_vs_reference'], 3)} | "
          f"{d['quantised_ray_mismatched_pixels']:,} ({d['quantised_ray_real_error_pixels']:,}) | "
          f"{d['ray_format_pixels']:,} | {'yes' if d['paper_rule_warning'] else 'no'} |")
    w("")
    wt = {sc: runs.render(sec, sc, res, opts + ["--watertight"]) for sc in SCENES}
    w(f"**The crack-free compile** (`--watertight`, docs/datapath.md §5) against the default, "
      f"{res}×{res}, same settings:\n")
    w("| scene | split vertices | snapped | no longer fit | max vertex error (world units) | "
      "mean depth error | the board's holes along its rays (reference-only silhouette) | cycles |")
    w("|---|---:|---:|---:|---:|---:|---:|---:|")
    for sc in SCENES:
        d, e = table[res].get(sc), wt.get(sc)
        if not d or not e or e.get("split_vertices") is None:
            w(f"| `{sc}` | — | — | — | — | — | — | — |")
            continue
        w(f"| `{sc}` | {d['split_vertices']:,} → {e['split_vertices']:,} | {e['snapped_vertices']:,} | "
          f"{e['unsnapped_triangles']:,} | {d['max_quant_error']:,.0f} → {e['max_quant_error']:,.0f} | "
          f"{d['depth_error_mean']:.3g} → {e['depth_error_mean']:.3g} | "
          f"{d['quantised_ray_silhouette_reference_only_pixels']:,} → "
          f"{e['quantised_ray_silhouette_reference_only_pixels']:,} | {d['cycles']:,} → {e['cycles']:,} |")
    w("")
    st = stability_tables(tm3)
    w("**The stability suite** (`tm3 stability`, hostdrv/ref/stability.c; `make test` checks its "
      "goals in `stability_suite`): generated meshes for each failure case, traced by brute "
      "force along rays in the board's format (integer origins, 16-bit directions, the same "
      "for every method) with the paper's fixed-point Moller-Trumbore (the chip's arithmetic, "
      "bit-exact), Moller-Trumbore in double and the watertight test of Woop, Benthin and Wald "
      "(2013) in double, on the triangles as the board decodes them from the compile as today "
      "and from the crack-free one. A hole is a ray that must hit (its target lies inside a "
      "continuous surface, or it starts inside a closed one; for the grazing cases: the "
      "board's ray crosses the plane inside the grid) and hits nothing; a double hit is a "
      "hitting ray whose nearest depth two or more triangles share (inclusive edges: not an "
      "error); the depth error is against Moller-Trumbore in double on the float mesh's own "
      "vertices, whose holes are the column \"float mesh\". The watertight method in fixed "
      "point (deliverable 2 of issue 14) is not built yet.\n")
    w(st["md"] if st else "(tm3 stability failed: see the failures below)\n")


# ---- 5b. number formats ------------------------------------------------------------------

def write_levels(w, charts, lv, fs, fmts):
    """Section 5c: wall time against timing error per fidelity level and quantum."""
    w("### 5c. Fidelity levels: what each costs and what it gets wrong\n")
    w(f"Per scene at **{fs}×{fs}** (paper rule, two controllers, prototype board): the "
      "cycle-exact run (channel clocks, `--fidelity fast`), temporal decoupling with windows of "
      "N cycles (`--quantum N`; N = 4, the link latency, is exact), and the untimed run "
      "(`--fidelity untimed`: the same pixels and triangle/node counters, no cycles). *Timing "
      "error* = |cycles − exact cycles| ÷ exact cycles; *late* = messages handled after their "
      "arrival; *wall* = the board's `wall_seconds`.\n")
    w("| scene | level | wall s | speed vs exact | cycles | timing error | late messages | same image |")
    w("|---|---|---:|---:|---:|---:|---:|---|")
    dat = "# scene level wall_seconds timing_error_percent (5c; untimed: no cycles, error column -1)\n"
    keys = ["exact"] + [f"q{q}" for q in QUANTA] + ["untimed"]
    for sc in SCENES:
        ex = lv.get((sc, "exact"))
        if not ex:
            continue
        for k in keys:
            d = lv.get((sc, k))
            if not d:
                continue
            name = {"exact": "exact (channel clocks)", "untimed": "untimed"}.get(k, f"quantum {k[1:]}")
            same = "yes" if d.get("image_hash") == ex.get("image_hash") else "**no**"
            if d.get("cycles") is None:
                err_txt, cyc, e = "no cycles", "–", -1.0
            else:
                e = abs(d["cycles"] - ex["cycles"]) / ex["cycles"] * 100
                err_txt, cyc = f"{e:.2f} %", f"{d['cycles']:,}"
            late = d.get("late_messages")
            w(f"| `{sc}` | {name} | {d['wall_seconds']:.3f} | {ex['wall_seconds'] / d['wall_seconds']:.2f}× | "
              f"{cyc} | {err_txt} | {fmt_int(late) if late is not None else '–'} | {same} |")
            dat += f"{sc} {k} {d['wall_seconds']:.5f} {e:.4f}\n"
    w("")
    # findings, from the table
    best = []
    for sc in SCENES:
        ex = lv.get((sc, "exact"))
        qs = [(lv.get((sc, f"q{q}")), q) for q in QUANTA]
        ok = [(d["wall_seconds"], q) for d, q in qs if d and d.get("cycles") is not None and ex
              and abs(d["cycles"] - ex["cycles"]) / ex["cycles"] <= 0.02]
        un = lv.get((sc, "untimed"))
        if ex and un:
            best.append((sc, ex["wall_seconds"] / un["wall_seconds"],
                         min(ok)[1] if ok else None,
                         ex["wall_seconds"] / min(ok)[0] if ok else None))
    if best:
        fastest = []
        for sc in SCENES:
            ex = lv.get((sc, "exact"))
            qs = [(lv.get((sc, f"q{q}")), q) for q in QUANTA[1:]]
            qs = [(ex["wall_seconds"] / d["wall_seconds"], abs(d["cycles"] - ex["cycles"]) / ex["cycles"], q)
                  for d, q in qs if d and ex and d.get("cycles") is not None]
            if qs:
                fastest.append((sc, max(qs)))
        w("Untimed runs are " + ", ".join(f"`{sc}` {u:.1f}×" for sc, u, _, _ in best)
          + " faster than the exact ones (at this size the board's fixed costs - scene upload, "
          "eight tiles - are much of an untimed run). Temporal decoupling within 2 % of the exact "
          "cycles: " + ", ".join(f"`{sc}` quantum {q} at {x:.2f}× the exact run's speed" if q else
                                 f"`{sc}` none" for sc, _, q, x in best)
          + (" (a quantum of 4 is the link latency: exact, and a barrier every 4 cycles). The "
             "fastest quantum per scene: " + ", ".join(
                 f"`{sc}` {sp:.2f}× at quantum {q}, cycles off by {e * 100:.0f} %" for sc, (sp, e, q) in fastest)
             + ". " if fastest else ". ")
          + "The hierarchy unit and the intersection unit wait for each other on every request, so "
          "a window of N cycles delays each round trip by up to N cycles and the run's cycles grow "
          "with N; the channel clocks already synchronise once per message, so no window buys "
          "more than a small factor of speed, and none that does keeps the timing. The levels that "
          "pay are the exact one (for timing) and the untimed one (for images and counters).\n")
    scen = [sc for sc in SCENES if lv.get((sc, "exact"))]
    plots = []
    for i, sc in enumerate(scen):
        plots.append(f"DAT using ($4 >= 0 && strcol(1) eq '{sc}' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) "
                     f"with linespoints lc {i + 1} pt 7 title '{sc}: exact and quanta'")
        plots.append(f"DAT using ($4 < 0 && strcol(1) eq '{sc}' ? $3 : 1/0):(0.01) with points lc {i + 1} pt 5 ps 1.6 "
                     f"title '{sc}: untimed (no cycles)'")
    charts.chart("fidelity_levels", dat, f"""set title 'Wall time against timing error per fidelity level ({fs}x{fs}; exact and untimed plotted at 0.01 %)'
set xlabel 'board wall seconds (log scale)'
set ylabel 'timing error vs the cycle-exact run, % (log scale)'
set logscale x
set logscale y
set grid
set key outside right
plot {', '.join(plots)}
""")
    w(charts.md("fidelity_levels", "wall time against timing error per fidelity level",
                [d["cmd"] for d in lv.values() if d]))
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
    plots2 = []
    for i, sc in enumerate(scen):
        plots2.append(f"DAT using (strcol(1) eq '{sc}' && strcol(2) eq 'level' ? $4 : 1/0):5 with points lc {i + 1} "
                      f"pt 7 ps 1.3 title '{sc}: fidelity levels (one image)'")
        plots2.append(f"DAT using (strcol(1) eq '{sc}' && strcol(2) eq 'format' ? $4 : 1/0):5 with points lc {i + 1} "
                      f"pt 4 title '{sc}: number formats (5b)'")
    charts.chart("levels_image_error", dat2, f"""set title 'Wall time against image error ({fs}x{fs}): fidelity levels keep the image, number formats change it'
set xlabel 'board wall seconds (log scale)'
set ylabel 'pixels naming another triangle than the double reference, %'
set logscale x
set grid
set key outside right
plot {', '.join(plots2)}
""")
    w(charts.md("levels_image_error", "wall time against image error: levels and number formats",
                [d["cmd"] for d in list(lv.values()) + list(fmts.values()) if d]))
    w("Every fidelity level gives the same image (`same image` above), so its image error is "
      "that of the exact run; the number formats of 5b change the image, and the second chart "
      "puts both on one axis of wall time.\n")


def write_formats(w, charts, fmts, fs):
    """Tables, chart and findings of the number-format sweeps."""
    rel = charts.relout
    w(f"### 5b. Number formats\n")
    w(f"Each format swept alone at **{fs}×{fs}**, everything else at the defaults (paper rule, "
      "two controllers, fast fidelity, prototype board). Two formats of the datapath can be "
      "changed per render (docs/datapath.md §8):\n\n"
      "- `--dir-bits N`: the eye-ray generator keeps N significant bits of each direction "
      "component (the 16-bit field's low 16 − N bits cleared). It changes which triangle a "
      "pixel sees, so its cost is `mismatch_vs_reference`. In hardware it would shrink the "
      "multipliers that take D (P = D × e2, v = Q · D); in cycles it costs nothing, since the "
      "pipeline's timing does not depend on operand widths here.\n"
      "- `--div-bits N`: the divider makes N quotient bits, one per cycle, so every result "
      "leaves 31 − N cycles sooner; t becomes Q15.(N−15), u and v Q1.(N−1). Triangle ids "
      "hardly move (the nearest-hit comparison only loses ties it could split before), so "
      "its cost shows in the distances: `depth_error_mean` is the mean relative error of the "
      "eye distance against the double reference, over the pixels where both see the same "
      "triangle.\n")
    head = "| scene | " + " | ".join(f"{b} bits" for b in DIR_BITS) + " | 16 bits (default) |"
    w("**Ray directions**: pixels differing from the double reference (cycles relative to "
      "16-bit directions in brackets; with the hierarchy, other rays visit other boxes).\n")
    w(head)
    w("|---|" + "---:|" * (len(DIR_BITS) + 1))
    for sc in SCENES:
        b0 = fmts.get((sc, "base"))
        if not b0:
            continue
        cells = []
        for b in DIR_BITS:
            d = fmts.get((sc, f"dir{b}"))
            cells.append(f"{fmt_pct(d['mismatch_vs_reference'])} ({d['cycles'] / b0['cycles']:.2f})"
                         if d else "—")
        w(f"| `{sc}` | " + " | ".join(cells) + f" | {fmt_pct(b0['mismatch_vs_reference'])} |")
    w("")
    w("**Divider**: mean relative depth error, pixels differing from the reference, and "
      "hardware time relative to the 31-bit divider — with two controllers (the default) and, "
      "for 16 bits, with one.\n")
    w("| scene | divider | depth error (mean) | depth error (max) | mismatch | cycles | rel. time, 2 ctrl | rel. time, 1 ctrl |")
    w("|---|---:|---:|---:|---:|---:|---:|---:|")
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
            w(f"| `{sc}` | {b} | {d['depth_error_mean']:.2e} | {d['depth_error_max']:.2e} | "
              f"{fmt_pct(d['mismatch_vs_reference'])} | {d['cycles']:,} | "
              f"{d['cycles'] / b0['cycles']:.3f} | {one} |")
    w("")
    w(formats_text(fmts))
    abbrev = {"landscape-a": "LA", "landscape-b": "LB", "rainstorm": "RS", "sphere": "SP",
              "tm3-model": "TM"}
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
    p3 = ", ".join(f"DAT index {2 * i + 1} using 1:3 with linespoints lw 2 pt {i + 4} lc {i + 1} title '{abbrev[sc]}, 2 controllers'"
                   for i, sc in enumerate(names))
    p3 += ", " + ", ".join(f"DAT index {2 * i + 1} using 1:4 with points ps 2 pt {i + 4} lc {i + 1} title '{abbrev[sc]}, 1 controller'"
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
    w(charts.md("number_formats", "number formats: accuracy and hardware time",
                [d["cmd"] for d in fmts.values() if d]))


def saved(new, old):
    """'5.9 %', or 'none' when the change is below 0.05 % either way."""
    x = 100 * (1 - new / old)
    return "none" if abs(x) < 0.05 else f"{x:.1f} %"


def formats_text(fmts):
    parts = []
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
        x = f"`{sc}`: "
        x += (f"{min(ok)}-bit directions keep the error within twice the default's (+0.1 point)"
              if ok else "every narrower direction format at least doubles the error")
        if d16:
            x += (f"; a 16-bit divider saves {saved(d16['cycles'], b0['cycles'])} of the "
                  f"hardware time with two controllers")
            if c1a and c1b:
                x += f" and {saved(c1a['cycles'], c1b['cycles'])} with one"
            x += (f", for {d16['depth_error_mean'] / b0['depth_error_mean']:.1f}× the depth error "
                  f"({d16['depth_error_mean']:.1e}) and "
                  f"{d16['mismatched_pixels'] - b0['mismatched_pixels']:+d} differing pixels")
        parts.append(x)
    return ("; ".join(parts) + ". ") if parts else ""


# ---- observations (worded from the numbers) ----------------------------------------------

def pattern_text(pat, table, res, big):
    ok = [sc for sc in SCENES if pat[sc][1] is not None]
    if len(ok) < len(SCENES):
        return "*Some runs failed; the pattern is incomplete.*\n"
    lines = []
    order_p = sorted(SCENES, key=lambda s: pat[s][0])
    order_r = sorted(SCENES, key=lambda s: pat[s][1])
    lines.append(f"Order from fastest to slowest: paper {' < '.join(order_p)}; ours "
                 f"{' < '.join(order_r)}.")
    far = [(sc, pat[sc][1] / pat[sc][0]) for sc in SCENES if sc != "landscape-a"]
    close = [f"`{sc}` ({q:.2f})" for sc, q in far if 0.8 <= q <= 1.25]
    off = [f"`{sc}` ({q:.2f})" for sc, q in far if not 0.8 <= q <= 1.25]
    if close:
        lines.append(f"Within 25 % of the paper's ratio: {', '.join(close)}.")
    if off:
        lines.append(f"Further off (ours ÷ paper): {', '.join(off)}.")
    d = {sc: table[res].get(sc) for sc in SCENES}
    if all(d.values()):
        share = {sc: 6 * (x.get("node_tests") or 0) / ((x.get("triangle_tests") or 0)
                                                     + 6 * (x.get("node_tests") or 0))
                 for sc, x in d.items()}
        rpp = {sc: x["isect_records"] / x["pixels"] for sc, x in d.items()
               if x.get("isect_records")}
        small = [sc for sc in ("sphere", "tm3-model")]
        lo_s, hi_s = (round(100 * min(share[s] for s in small)),
                      round(100 * max(share[s] for s in small)))
        rpr = {sc: x["isect_records"] / x["isect_requests"] for sc, x in d.items()
               if x.get("isect_records") and x.get("isect_requests")}
        if len(rpp) == len(SCENES) and len(rpr) == len(SCENES):
            lines.append(
                "Our small scenes cost more, relative to landscape-a, than the paper's did. The "
                "table above says where: in `sphere` and `tm3-model` "
                + (f"{lo_s} %" if lo_s == hi_s else f"{lo_s}–{hi_s} %")
                + " of the records FPGA 0 reads are box quads, against "
                f"{100 * share['landscape-a']:.0f} % for landscape-a; their three-level "
                "trees over leaves of about 8 triangles cost "
                + ", ".join(f"`{s}` {rpp[s]:.0f}" for s in small)
                + f" records per pixel against landscape-a's {rpp['landscape-a']:.0f}. "
                "Their datapath is also idle more often (lower \"busy\"): a request brings "
                + ", ".join(f"{rpr[s]:.0f}" for s in small)
                + f" records against landscape-a's {rpr['landscape-a']:.0f}, which leaves the "
                "pipeline's fill and the controllers' turn-arounds exposed: the "
                "\"hardware overhead required for each ray\" of the paper's §5.2. The paper's hierarchy for these scenes (its shape, leaf sizes and "
                "box tests) is not given, and neither is how much of the frame they fill; "
                f"ours hit {100 * d['sphere']['hit_pixels'] / d['sphere']['pixels']:.0f} % "
                f"(sphere) and "
                f"{100 * d['tm3-model']['hit_pixels'] / d['tm3-model']['pixels']:.0f} % "
                "(tm3-model) of the pixels.")
    drift = max(abs(pat[sc][2] / pat[sc][1] - 1) for sc in SCENES if pat[sc][2])
    lines.append(f"The pattern hardly depends on the size (at most {100 * drift:.0f} % change "
                 f"from {res}² to {big}²), so it cannot pin the resolution down; it tests our "
                 "scenes and hierarchy against the paper's instead. Where a scene is off, the "
                 "cause is in how our reconstruction of it is built and bounded "
                 "(docs/scenes.md, docs/hierarchy.md): the paper gives triangle counts and "
                 "pictures, not the meshes or their hierarchy.")
    return " ".join(lines) + "\n"


def pov_text(pov_t, table, res, big):
    t = pov_t[res]
    if len(t) < len(SCENES):
        return ""
    parts = []
    la = t.get("landscape-a")
    if la:
        parts.append(f"POV-Ray 3.1 took 6.93 s on landscape-a in 2003; POV-Ray 3.7 here takes "
                     f"{la['parse_cpu_s'] + la['trace_cpu_s']:.3f} CPU-s at {res}² "
                     f"({(la['parse_cpu_s'] + la['trace_cpu_s']) / 6.93 * 100:.1f} % of it), "
                     f"of which {la['parse_cpu_s']:.3f} s is parsing and building the mesh tree.")
    rs = t.get("rainstorm")
    if la and rs:
        today = (la["parse_cpu_s"] + la["trace_cpu_s"]) / (rs["parse_cpu_s"] + rs["trace_cpu_s"])
        parts.append(f"In 2003 POV-Ray 3.1 took {6.93 / 0.29:.0f}× as long on landscape-a as on "
                     f"the rainstorm; POV-Ray 3.7 takes {today:.1f}× as long. Whatever made "
                     "the 2003 landscapes slow (perhaps how 3.1 stored and bounded 51,200 "
                     "triangles: the paper does not say how they were written) is gone, and "
                     "with it most of the paper's 23× and 17.5×.")
    sp = {sc: ratio(t[sc]["parse_cpu_s"] + t[sc]["trace_cpu_s"], hw_s(table[res].get(sc)))
          for sc in SCENES}
    faster = [sc for sc in SCENES if sp[sc] is not None and sp[sc] > 1]
    if faster:
        parts.append("The emulated 2003 prototype is still faster than today's software on "
                     + ", ".join(f"`{s}`" for s in faster) + ".")
    else:
        parts.append("Today's software, on one core, beats the 2003 prototype on every scene. "
                     "The paper credits its lead to memory bandwidth against a 2003 desktop; "
                     "a CPU of today, with the scene in its caches, no longer loses that race.")
    return " ".join(parts) + "\n"


def accuracy_text(pov_s, cmp_bp, table, res, big):
    parts = []
    for size in (res, big):
        s = [pov_s[size].get(sc) for sc in SCENES]
        if all(s):
            n = sum(x["disagree"] for x in s)
            parts.append(f"At {size}² POV-Ray and the reference disagree on {n} of "
                         f"{5 * size * size:,} pixels over the five scenes.")
        c = [cmp_bp[size].get(sc) for sc in SCENES]
        if all(c):
            n = sum(x["board_only"] + x["pov_only"] for x in c)
            parts.append(f"The board and POV-Ray disagree on hit/miss for {n} pixels "
                         f"({100 * n / (5 * size * size):.3f} %).")
    parts.append("Since POV-Ray and our double reference agree on what is hit, the "
                 "board ↔ POV-Ray differences are the board's own fixed-point effects on "
                 "silhouettes (its 16-bit ray directions and quantised vertices, "
                 "docs/render.md \"Mismatch against the reference\"); the triangle-id "
                 "mismatch is larger because it also counts the neighbouring triangle at "
                 "interior edges, and under the paper's traversal rule a farther triangle "
                 "(tm3-model).")
    return " ".join(parts) + "\n"


def speed_text(table, trade, res, big, P):
    d = [table[s].get(sc) for s in (res, big) for sc in SCENES]
    d = [x for x in d if x]
    if not d:
        return ""
    rtf = [x["cycles"] / x["wall_seconds"] / PROTO_HZ for x in d]
    txt = (f"Across the section-1 runs the emulator runs the board at {min(rtf):.2f}–{max(rtf):.2f} "
           "of the real prototype's speed (median "
           f"{statistics.median(rtf):.2f}). The chips synchronise per message, not per window "
           "of link latency (docs/architecture.md, \"Time and determinism\"): a chip takes a "
           "step when a message or its own event is due and its inputs' clocks let it, so the "
           "cost follows the messages between the chips rather than the emulated cycles")
    spr = [x["sync_steps_per_request"] for x in d if x.get("sync_steps_per_request")]
    if spr:
        txt += (f" — {min(spr):.1f}–{max(spr):.1f} steps of all four chips per request to the "
                "intersection unit")
    st = [x for x in d if x.get("sync_steps") and x.get("wall_seconds")]
    if st:
        us = [x["wall_seconds"] / x["sync_steps"] * 1e6 for x in st]
        txt += f"; a step costs {min(us):.1f}–{max(us):.1f} µs of board wall time here"
    cw = [x for x in d if x.get("chip_work_seconds") and x.get("wall_seconds")]
    if cw:
        frac = []
        for x in cw:
            work = [v for v in x["chip_work_seconds"] if v is not None]
            frac.append(sum(work) / x["wall_seconds"])
        txt += (f", and the chips' own work (role code, summed over the four chips) is "
                f"{min(frac) * 100:.0f}–{max(frac) * 100:.0f} % of the wall time: the rest is waiting "
                "for a peer to be scheduled on one of the 2 cores")
        est = []
        for x in cw:
            work = [v for v in x["chip_work_seconds"] if v is not None]
            if x.get("sync_steps"):
                est.append(x["wall_seconds"] / (sum(work) + x["sync_steps"] * 1e-6))
        if est:
            txt += (". With a core per chip that waiting would go: what would remain is the chips' own "
                    "work (at most their sum, since the hierarchy unit and the intersection unit "
                    "mostly wait for each other) plus about a microsecond of lock and closure per "
                    f"step, {min(est):.1f}–{max(est):.1f}× today's speed by these counters (an estimate, "
                    "not a measurement)")
    txt += (". Before this scheme the four chips met at a barrier every 4-cycle window while "
            "busy (338,049 windows for `landscape-a` at 256²) and the emulator ran 60–110 times "
            "slower than the prototype; the `make bench` table below measures both builds side "
            "by side.")
    return txt


def trade_text(trade, ts):
    parts = []
    for sc in SCENES:
        p, e = trade.get((sc, "paper-fast")), trade.get((sc, "exact-fast"))
        b = trade.get((sc, "brute-fast"))
        if p and e:
            x = (f"`{sc}`: exact rule {fmt_pct(e['mismatch_vs_reference'])} against paper "
                 f"{fmt_pct(p['mismatch_vs_reference'])}, for {e['cycles'] / p['cycles']:.2f}× "
                 "the hardware time")
            if b:
                x += (f"; brute force {fmt_pct(b['mismatch_vs_reference'])} for "
                      f"{b['cycles'] / p['cycles']:.0f}× the hardware time and "
                      f"{b['wall_seconds'] / p['wall_seconds']:.1f}× the wall time")
            parts.append(x)
    txt = ("; ".join(parts) + ". ") if parts else ""
    same = [sc for sc in SCENES if trade.get((sc, "exact-fast")) and trade.get((sc, "brute-fast"))]
    if same:
        eq = [sc for sc in same if trade[(sc, "exact-fast")]["mismatched_pixels"]
              == trade[(sc, "brute-fast")]["mismatched_pixels"]]
        if len(eq) == len(same):
            txt += ("Where both ran, the exact rule has exactly the error of brute force: it "
                    "finds the same nearest triangle, so the hierarchy costs no accuracy and "
                    "brute force only costs time. ")
        else:
            txt += ("The exact rule and brute force differ in error on "
                    + ", ".join(f"`{sc}`" for sc in same if sc not in eq) + ". ")
    fid = [(sc, k) for sc in SCENES for k in ("paper", "exact", "brute")
           if trade.get((sc, k + "-fast")) and trade.get((sc, k + "-cycle"))]
    if fid:
        same_bits = all(trade[(sc, k + "-fast")]["cycles"] == trade[(sc, k + "-cycle")]["cycles"]
                        and trade[(sc, k + "-fast")]["mismatched_pixels"]
                        == trade[(sc, k + "-cycle")]["mismatched_pixels"] for sc, k in fid)
        r = [trade[(sc, k + "-cycle")]["wall_seconds"] / trade[(sc, k + "-fast")]["wall_seconds"]
             for sc, k in fid]
        txt += (("Cycle-stepped and fast fidelity gave the same cycles and the same error in "
                 "every pair" if same_bits else
                 "**Cycle-stepped and fast fidelity differ in cycles or error in some pair**")
                + f"; the cycle-stepped model took {min(r):.1f}–{max(r):.1f}× the wall time of "
                "the fast one (median "
                f"{statistics.median(r):.1f}×; below about a second a run is dominated by "
                "start-up and the machine's noise). ")
    gain = [(sc, trade[(sc, "paper-fast")]["mismatch_vs_reference"]
             - trade[(sc, "exact-fast")]["mismatch_vs_reference"],
             trade[(sc, "exact-fast")]["cycles"] / trade[(sc, "paper-fast")]["cycles"])
            for sc in SCENES if trade.get((sc, "paper-fast")) and trade.get((sc, "exact-fast"))]
    if gain:
        best = max(gain, key=lambda g: g[1])
        txt += (f"Of the rule options, the traversal rule is the trade: the paper's first-leaf rule "
                f"saves {100 * (1 - 1 / max(g[2] for g in gain)):.0f} % of the hardware time at most "
                f"and costs up to {100 * best[1]:.2f} points of error (`{best[0]}`). ")
    d8 = [(sc, trade[(sc, "dir-8")], trade[(sc, "paper-fast")]) for sc in SCENES
          if trade.get((sc, "dir-8")) and trade.get((sc, "paper-fast"))]
    d16 = [(sc, trade[(sc, "div-16")], trade[(sc, "paper-fast")]) for sc in SCENES
           if trade.get((sc, "div-16")) and trade.get((sc, "paper-fast"))]
    if d8:
        cost = [100 * (d["mismatch_vs_reference"] - p["mismatch_vs_reference"]) for _, d, p in d8]
        txt += (f"Of the number formats, 8-bit ray directions cost {min(cost):.1f}–{max(cost):.1f} "
                "points of error and buy no time here (they would buy multiplier area)")
        if d16:
            change = [100 * (d["cycles"] / p["cycles"] - 1) for _, d, p in d16]
            cost = [100 * (d["mismatch_vs_reference"] - p["mismatch_vs_reference"]) for _, d, p in d16]
            txt += (f"; a 16-bit divider changes the hardware time by {min(change):+.1f} to "
                    f"{max(change):+.1f} % and the error by {min(cost):+.2f} to {max(cost):+.2f} points "
                    "(its real cost is depth precision, section 5b)")
        txt += "."
    return txt + "\n"


def enh_text(enh, table, res, pov_t):
    rows = [(sc, enh.get(sc), table[res].get(sc)) for sc in SCENES]
    rows = [(sc, e, p) for sc, e, p in rows if e and p]
    if not rows:
        return "*The enhanced runs failed; see the failures at the end.*\n"
    crs = {sc: p["cycles"] / e["cycles"] for sc, e, p in rows}
    rate = {sc: datapath_tests(e) / hw_s(e) for sc, e, _ in rows}
    lo, hi = min(crs, key=crs.get), max(crs, key=crs.get)
    txt = (f"Our enhanced profile needs {crs[lo]:.2f}× (`{lo}`) to {crs[hi]:.2f}× (`{hi}`) "
           "fewer cycles than our prototype on the same images; the paper's factor 12 is 6× "
           "fewer cycles and then 2× the clock. Its test rate is "
           f"{min(rate.values()) / 1e6:.0f}–{max(rate.values()) / 1e6:.0f} M tests/s against "
           "the paper's 600 M (6 datapaths × 100 MHz, every datapath busy every cycle). ")
    proto_rate = {sc: datapath_tests(p) / hw_s(p) for sc, _, p in rows}
    txt += ("Our prototype runs at "
            f"{min(proto_rate.values()) / 1e6:.0f}–{max(proto_rate.values()) / 1e6:.0f} M "
            "tests/s of its 50 M peak. ")
    short = [sc for sc in crs if crs[sc] < 5.7]
    if not short:
        txt += ("So the emulated enhanced system reaches the paper's assumption of six times "
                "the prototype's tests per cycle on every scene (within 5 %). ")
    else:
        txt += ("Short of 6× (below 5.7): " + ", ".join(f"`{sc}`" for sc in short) + ". ")
        busy = {sc: (p.get("datapath_utilization"), e.get("datapath_utilization"))
                for sc, e, p in rows}
        rpr = {sc: ratio(p.get("isect_records"), p.get("isect_requests")) for sc, _, p in rows}
        if all(busy[sc][0] and busy[sc][1] and rpr[sc] for sc in short):
            txt += ("There the datapaths are busy less of the time than in the prototype ("
                    + ", ".join(f"`{sc}` {100 * busy[sc][0]:.0f} % → {100 * busy[sc][1]:.0f} %"
                                for sc in short)
                    + "). Their requests are short ("
                    + ", ".join(f"{rpr[sc]:.0f}" for sc in short)
                    + " records; section 1): with one record per cycle a request streams in "
                    "a third of the prototype's time, while what each request costs around it "
                    "(the controllers' queue and depth-sort work, the link latency the profile "
                    "keeps from the four-chip board, the pipeline's fill) stays the same "
                    "number of cycles, so it is hidden less. ")
            rest = [sc for sc in crs if sc not in short]
            if rest:
                txt += ("The other scenes' longer requests ("
                        + ", ".join(f"`{sc}` {rpr[sc]:.0f}" for sc in rest)
                        + " records) keep the datapaths fed: "
                        + span([crs[sc] for sc in rest], "{:.2f}") + "× fewer cycles. ")
        else:
            txt += ("There the six datapaths are not all fed: every request's fixed cost "
                    "(controllers, link latency, pipeline fill) is hidden less once records "
                    "stream three times faster. ")
        txt += "The paper projected from peak throughput and did not model this. "
    t1 = {sc: ratio(hw_s(p), PAPER[sc][2]) for sc, _, p in rows}
    t2 = {sc: ratio(hw_s(e), PAPER[sc][4]) for sc, e, _ in rows}
    txt += ("Against the paper's Table 2 itself, ours ÷ paper is "
            + ", ".join(f"`{sc}` {t2[sc]:.2f}" for sc in t2)
            + "; in Table 1 it was " + ", ".join(f"{t1[sc]:.2f}" for sc in t1)
            + ": the difference from Table 2 is mostly the Table 1 difference carried over "
            "(our reconstruction of the scenes and hierarchy), and for the scenes short of "
            "6× the lost scaling on top. ")
    txt += ("Not modelled by our profile either way: on-die links of a single chip, DDR "
            "refresh and bank conflicts (docs/architecture.md \"Board profiles\").")
    t = pov_t.get(res, {})
    sp = [(sc, ratio(t[sc]["parse_cpu_s"] + t[sc]["trace_cpu_s"], hw_s(e)))
          for sc, e, _ in rows if t.get(sc)]
    if sp:
        txt += (" Against today's POV-Ray (section 2, parse + trace CPU) the enhanced "
                "profile's speedup would be " + ", ".join(f"`{sc}` {v:.1f}×" for sc, v in sp)
                + " (paper Table 2: 288×, 213×, 4×, 34×, 18× against POV-Ray 3.1).")
    return txt + "\n"


if __name__ == "__main__":
    main()
