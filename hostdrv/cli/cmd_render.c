/*
 * cmd_render.c - `tm3 [--board SOCKET] render SCENE [options]`: the main job of
 * the product.  Loads a built-in scene (scenes/scenes.h) or an OBJ/PLY file,
 * compiles it (with the bounding hierarchy by default, or brute force), builds the
 * shading table, uploads everything to the board by DMA, programs the chips
 * (FPGA 0 intersection unit, FPGA 1 hierarchy unit, FPGA 2 test jig, FPGA 3
 * shader), traces the image tile by tile, reads the framebuffer back by DMA and
 * writes it with OpenImageIO (hostdrv/io/image.h; EXR adds id/t/u/v).  It then
 * compares every pixel's triangle with the double-precision reference tracer
 * (hostdrv/ref/reftrace.h), prints a summary and, with --stats, writes the numbers as
 * JSON.  Every failure is one line on stderr naming the problem, exit 1 (2 for
 * usage), and leaves no output file behind.  docs/render.md.
 */
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "cli.h"
#include "scenes.h"
#include "cli_scene.h"
#include "hier_build.h"
#include "image.h"
#include "isect.h"
#include "mesh.h"
#include "outpath.h"
#include "reftrace.h"
#include "render.h"
#include "render_hier.h"
#include "scene_compile.h"
#include "tm3drv.h"
#include "tm3_placement.h"
#include "trace.h"

/* >>> The default of --hierarchy: 1 = on (the paper's design), 0 = brute force. <<< */
#define CMD_RENDER_DEFAULT_HIERARCHY 1

#if CMD_RENDER_DEFAULT_HIERARCHY
#define HIERARCHY_DEFAULT_TEXT "on"
#else
#define HIERARCHY_DEFAULT_TEXT "off"
#endif

#define EXIT_FAIL 1
#define EXIT_USAGE 2
#define DEFAULT_SIZE 256u
#define DEFAULT_TILES 8u                 /* tiles per image unless --tile-rows: progress steps */
#define NO_TIMEOUT_MS (24 * 3600 * 1000) /* per tile, when --timeout is not given */
#define MIN_FILL (1.0 / 1024)            /* smallest scene scale (scene_opts.fill) an eye may force */
#define PROGRESS_AFTER_S 1.0
#define PROGRESS_BAR 30

static const char help_text[] =
    "usage: tm3 [--board SOCKET|usb[:VID:PID[:SERIAL]]] [--timeout SEC] render SCENE [options]\n"
    "\n"
    "Render SCENE on the board: upload it by DMA, program the four chips, trace the\n"
    "image tile by tile, read the framebuffer back and write it.  SCENE is a built-in\n"
    "scene (landscape-a, landscape-b, rainstorm, sphere, tm3-model) or a mesh file\n"
    "(OBJ, PLY or anything assimp reads).\n"
    "\n"
    "options:\n"
    "  -W, --width N        image width in pixels, 1..16384 (default 256)\n"
    "  -H, --height N       image height in pixels, 1..16384 (default 256)\n"
    "  -o FILE              write the image: .png, .tif/.tiff (RGB8) or .exr (RGB plus\n"
    "                       channels id (mesh triangle, 0xffffffff = miss), t (distance\n"
    "                       from the eye in scene units), u, v (the board's barycentrics))\n"
    "  --camera EYE:LOOK[:FOV[:UP]]\n"
    "                       pinhole camera: EYE and LOOK as x,y,z in scene units, FOV\n"
    "                       the vertical field of view in degrees (0..180, default 45),\n"
    "                       UP as x,y,z (default 0,0,1 for built-in scenes, 0,1,0 for\n"
    "                       files).  Example: --camera 3,-4,2:0,0,0:40.  Default: the\n"
    "                       built-in scene's camera, or for a file a camera that frames\n"
    "                       its bounding box from the front right, above.\n"
    "  --stats FILE         write the run's numbers as one JSON object (docs/render.md)\n"
    "  --hierarchy on|off   trace through the bounding hierarchy unit (FPGA 1), or brute\n"
    "                       force over every triangle on FPGA 0 (default " HIERARCHY_DEFAULT_TEXT ")\n"
    "  --traversal paper|exact\n"
    "                       hierarchy rule: paper = a ray stops in the first leaf it\n"
    "                       hits in (default), exact = the true nearest hit\n"
    "  --leaf-target N      hierarchy: triangles per leaf aimed at (default: the scene's\n"
    "                       triangles / 512, at least 8); raise it when the boxes do\n"
    "                       not fit the SRAM\n"
    "  --controllers N      hierarchy controllers sharing FPGA 0, 1..6 (default 2; 6\n"
    "                       with --profile enhanced)\n"
    "  --profile prototype|enhanced\n"
    "                       board timing: the paper's prototype (default: 50 MHz, one\n"
    "                       memory pipe, 3 cycles per triangle read) or its projected\n"
    "                       enhanced system (paper section 6: 100 MHz, two memory banks\n"
    "                       each feeding 3 datapaths, a triangle per cycle, 6\n"
    "                       controllers; fast fidelity only).  Same image, other cycles\n"
    "  --list-profiles      print each profile's clock, pipes, read cycles and\n"
    "                       controllers as JSON lines (tools/results.py reads them)\n"
    "  --fidelity cycle|fast|untimed|auto\n"
    "                       how much of the board is modelled (default auto):\n"
    "                       cycle    FPGA 0 as a cycle-stepped pipeline; the same bits\n"
    "                                and cycles as fast, slower\n"
    "                       fast     cycle-exact: every unit timed by formula (the\n"
    "                                board's cycles, hardware time, utilisation)\n"
    "                       untimed  the same pixels and triangle/node counts as the\n"
    "                                cycle-exact run, but no time is modelled: no\n"
    "                                cycles, much faster\n"
    "                       auto     the cheapest level that gives what was asked:\n"
    "                                fast with --stats, --trace or --quantum (the\n"
    "                                stats carry the board's timing), else untimed\n"
    "                                (only an image was asked for)\n"
    "  --dir-bits N         ray direction format: significant bits per component of the\n"
    "                       eye rays the jig makes, 4..16 (default 16, the full field);\n"
    "                       fewer bits, coarser rays, same cycles\n"
    "  --div-bits N         divider format of FPGA 0: quotient bits, one per cycle,\n"
    "                       16..31 (default 31, the paper's); t becomes Q15.(N-15),\n"
    "                       u and v Q1.(N-1), and every result comes 31-N cycles sooner\n"
    "  --method paper|watertight\n"
    "                       intersection method of FPGA 0: paper = the paper's\n"
    "                       Moller-Trumbore datapath (default), watertight = Woop,\n"
    "                       Benthin and Wald's watertight test on the same records and\n"
    "                       number formats (no ray passes between two triangles that\n"
    "                       share an edge; crack-free, no holes in closed\n"
    "                       meshes); 2 more pipeline stages, same throughput; not with\n"
    "                       --fidelity cycle (docs/datapath.md §9)\n"
    "  --tile-rows N        image rows per tile (default: 1/8 of the image, at most\n"
    "                       what the jig's SRAM holds)\n"
    "  --link-latency N     inter-chip link latency in cycles for this render, 1..1024\n"
    "                       (default: the board's as it is, 4 unless tm3emu was started\n"
    "                       with another --link-latency); same image, other cycles.  On\n"
    "                       a standing board (--board) the board's latency is put back\n"
    "                       afterwards\n"
    "  --placement P        which chips of the embedded board share a process: per-chip\n"
    "                       (default: each FPGA its own process, the board's shape), one\n"
    "                       (all four in one process: fastest here), or a process number\n"
    "                       per chip such as 0,0,1,1.  Same cycles and image under every\n"
    "                       placement.  Not with --board (a standing board's placement is\n"
    "                       its tm3emu --placement)\n"
    "  --quantum N          temporal decoupling, 0..1048576 cycles (default: the board's\n"
    "                       as it is, 0 unless set): the chips meet every N cycles\n"
    "                       instead of following each link's clock; a message that\n"
    "                       arrives in a chip's past (sent within the same N cycles) is\n"
    "                       handled late, at the next meeting, so the cycle counts\n"
    "                       become approximate (the image stays the same).  N = the\n"
    "                       link latency gives the exact cycles; 0 is the exact\n"
    "                       channel clocks.  It does not pay for this design: a\n"
    "                       window that keeps the cycles within 2 % is slower than\n"
    "                       the default, longer ones are at most ~1.7x faster with\n"
    "                       the cycles off by 60 % or more (docs/results.md 5c).\n"
    "                       On a standing board (--board) the board's value\n"
    "                       is put back afterwards.  Timed runs only: refused with\n"
    "                       --fidelity untimed\n"
    "  --trace FILE         record every inter-chip and host-link message with its cycle:\n"
    "                       .pcap (Wireshark, tools/wireshark/tm3.lua), .vcd (GTKWave),\n"
    "                       .json (Chrome/Perfetto) or .tm3trace (raw); tracing changes\n"
    "                       no cycle count and no pixel (docs/tracing.md)\n"
    "  --trace-filter SPEC  what to keep, e.g. chips=0+1,kinds=0x10+0x11,from=N,to=N,\n"
    "                       links=2>1+host, ring=N (the last N cycles), snap=BYTES\n"
    "  --rounding crack-free|per-triangle\n"
    "                       the compile's vertex rounding (docs/datapath.md §5):\n"
    "                       crack-free (default) = every shared vertex decodes to one\n"
    "                       point in all its triangles, so no ray passes between two\n"
    "                       triangles that share an edge; per-triangle = each triangle\n"
    "                       rounds its offsets on its own, as the paper's format\n"
    "                       allows: less vertex error, but cracks can open (holes and\n"
    "                       see-through pixels).  Same SRAM format.  --watertight is\n"
    "                       crack-free\n"
    "  --no-reference       skip the comparison with the double-precision reference\n"
    "  --progress           show the progress bar even when stderr is not a terminal\n"
    "                       (it is shown for renders over a second: pixels done, from\n"
    "                       the board's count while a tile runs, and the time left)\n"
    "  --quiet              no summary on stdout\n"
    "  -h, --help           this text\n"
    "\n"
    "--timeout SEC (before `render`) limits every reply and each tile's run; without\n"
    "it a tile may run as long as it needs.\n"
    "exit status: 0 rendered, 1 failed (bad scene, board error, unwritable output),\n"
    "2 usage error\n";


/* --fidelity: what a render models (docs/render.md, "Fidelity"). */
enum fidelity_level { LEVEL_AUTO, LEVEL_CYCLE, LEVEL_FAST, LEVEL_UNTIMED };
static const char *const level_names[] = {"auto", "cycle", "fast", "untimed"};

struct render_args {
    const char *scene;
    uint32_t width, height;
    const char *out, *stats;
    const char *camera;  /* the --camera text, or NULL */
    int hierarchy;
    uint32_t traversal, controllers, fidelity, tile_rows; /* fidelity: FPGA 0's model, TM3_FIDELITY_* */
    enum fidelity_level requested, level; /* --fidelity as given (auto by default), and what runs */
    const char *level_why;                /* why auto chose level; NULL when it was named */
    uint32_t dir_bits, div_bits; /* number formats (docs/datapath.md §8) */
    uint32_t method;             /* --method: TM3_METHOD_PAPER or TM3_METHOD_WATERTIGHT (§9) */
    uint32_t link_latency;       /* --link-latency, cycles; 0: the board's as it is */
    uint32_t quantum;            /* --quantum, cycles; 0: exact channel clocks */
    int quantum_given;           /* --quantum was given (else the board's as it is) */
    const struct render_profile *profile; /* --profile (render_profile_find) */
    const char *trace, *trace_filter; /* --trace FILE, --trace-filter SPEC (docs/tracing.md) */
    int reference, quiet, progress;
    uint32_t leaf_target;        /* --leaf-target, triangles per leaf; 0: per scene */
    int watertight;              /* --rounding: 1 the crack-free compile (default), 0 per-triangle */
    const char *placement;       /* --placement of the embedded board, NULL: per-chip */
};

/* Everything a render holds, so one cleanup frees it. */
struct render_job {
    struct render_args a;
    int builtin;
    struct mesh mesh;
    struct mesh_report mrep;   /* what loading did to the mesh (warned about on stderr) */
    struct scene_camera scam;
    struct scene_image img;  /* brute force */
    struct hier_image hier;  /* hierarchy */
    int have_img, have_hier;
    const struct scene_image *geom;
    const uint32_t *tri_order;
    struct render_view view;
    uint32_t latency_was;      /* the board's link latency before --link-latency set it */
    int latency_set;           /* --link-latency was written to the board */
    uint32_t quantum_was;      /* the board's SYNC_QUANTUM before --quantum set it */
    int quantum_set;           /* --quantum was written to the board */
    uint32_t untimed_was;      /* the board's UNTIMED before this render set it */
    int untimed_set;           /* UNTIMED was written to the board */
    double fill;               /* scene_opts.fill that keeps the eye inside the world */
    struct tm3_camera cam;
    struct render_shade_table shade;
    struct render_result res;
    struct render_hier rh;
    uint32_t *ref_ids;
    struct tm3_hit *mesh_hits; /* res.hits with record ids turned into mesh ids */
    tm3drv *d;
    char stats_tmp[4096];      /* temporary stats file, "" when none */
};

/* "tm3 render: message" on stderr (and the --help hint for a usage error); returns code. */
#define fail(code, ...) cli_fail("render", (code), __VA_ARGS__)

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

/* ---- arguments ------------------------------------------------------------------ */

/* 1 when path ends in an extension image_write supports. */
static int image_ext_ok(const char *path)
{
    const char *dot = strrchr(path, '.'), *slash = strrchr(path, '/');
    if (!dot || (slash && dot < slash)) return 0;
    static const char *const ok[] = {".png", ".tif", ".tiff", ".exr"};
    for (size_t i = 0; i < sizeof ok / sizeof ok[0]; i++)
        if (!strcasecmp(dot, ok[i])) return 1;
    return 0;
}

/* Option o's value v as an integer in lo..hi into *out: 0, or 1 after the usage
 * message "O 'V': expected an integer in LO..HI" + note. */
static int int_option(const char *o, const char *v, uint32_t lo, uint32_t hi, const char *note, uint32_t *out)
{
    if (v && cli_parse_u32(v, lo, hi, out) == 0) return 0;
    fail(EXIT_USAGE, "%s '%s': expected an integer in %u..%u%s", o, v ? v : "", lo, hi, note);
    return 1;
}

/* Parse argv (argv[0] "render"); 0, EXIT_USAGE after a message, or -1 for --help. */
static int parse_args(int argc, char **argv, struct render_args *a)
{
    *a = (struct render_args){.width = DEFAULT_SIZE, .height = DEFAULT_SIZE,
                              .hierarchy = CMD_RENDER_DEFAULT_HIERARCHY,
                              .traversal = TM3_TRAVERSAL_PAPER, .controllers = 2,
                              .fidelity = TM3_FIDELITY_FAST, .requested = LEVEL_AUTO, .reference = 1,
                              .dir_bits = TM3_DIR_BITS, .div_bits = ISECT_DIV_CYCLES,
                              .profile = render_profile_at(0), .watertight = 1};
    int set_traversal = 0, set_controllers = 0, set_leaf = 0;
    for (int i = 1; i < argc; i++) {
        const char *o = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        int takes = 1, sized;
        char size_why[160];
        if ((sized = cli_common_option(o, v, &a->width, &a->height, &a->camera, size_why, sizeof size_why)) != 0) {
            if (sized == CLI_OPT_HELP) return -1;
            if (sized < 0) return fail(EXIT_USAGE, "%s", size_why);
        } else if ((sized = cli_rounding_option(o, v, &a->watertight, &takes, size_why, sizeof size_why)) != 0) {
            if (sized < 0) return fail(EXIT_USAGE, "%s", size_why);
        } else if (!strcmp(o, "--list-profiles")) {
            return -2;
        } else if (!strcmp(o, "-o") || !strcmp(o, "--stats")) {
            if (!v || !*v) return fail(EXIT_USAGE, "%s needs a file name", o);
            if (o[1] == 'o') {
                if (!image_ext_ok(v))
                    return fail(EXIT_USAGE, "-o '%s': unsupported image type (use .png, .tif, .tiff or .exr)", v);
                a->out = v;
            } else {
                a->stats = v;
            }
        } else if (!strcmp(o, "--hierarchy")) {
            if (!v || (strcmp(v, "on") && strcmp(v, "off")))
                return fail(EXIT_USAGE, "--hierarchy '%s': expected on or off", v ? v : "");
            a->hierarchy = !strcmp(v, "on");
        } else if (!strcmp(o, "--traversal")) {
            if (!v || (strcmp(v, "paper") && strcmp(v, "exact")))
                return fail(EXIT_USAGE, "--traversal '%s': expected paper or exact", v ? v : "");
            a->traversal = strcmp(v, "paper") ? TM3_TRAVERSAL_EXACT : TM3_TRAVERSAL_PAPER;
            set_traversal = 1;
        } else if (!strcmp(o, "--controllers")) {
            if (!v || cli_parse_u32(v, 1, 6, &a->controllers))
                return fail(EXIT_USAGE, "--controllers '%s': expected 1 to 6", v ? v : "");
            set_controllers = 1;
        } else if (!strcmp(o, "--trace")) {
            if (!v || trace_format_of(v) == TRACE_FMT_AUTO)
                return fail(EXIT_USAGE, "--trace '%s': expected FILE.pcap, .vcd, .json or .tm3trace", v ? v : "");
            a->trace = v;
        } else if (!strcmp(o, "--trace-filter")) {
            struct trace_opts to = {0};
            char why[256];
            if (!v || trace_opts_parse(&to, v, why, sizeof why))
                return fail(EXIT_USAGE, "--trace-filter '%s': %s", v ? v : "", v ? why : "needs a filter");
            a->trace_filter = v;
        } else if (!strcmp(o, "--profile")) {
            if (!v || !(a->profile = render_profile_find(v)))
                return fail(EXIT_USAGE, "--profile '%s': expected prototype or enhanced", v ? v : "");
        } else if (!strcmp(o, "--fidelity")) {
            int known = 0;
            for (int k = LEVEL_AUTO; k <= LEVEL_UNTIMED; k++)
                if (v && !strcmp(v, level_names[k])) a->requested = (enum fidelity_level)k, known = 1;
            if (!known)
                return fail(EXIT_USAGE, "--fidelity '%s': expected cycle, fast, untimed or auto", v ? v : "");
        } else if (!strcmp(o, "--dir-bits")) {
            if (int_option(o, v, TM3_CAMERA_DIR_BITS_MIN, TM3_DIR_BITS, "", &a->dir_bits)) return EXIT_USAGE;
        } else if (!strcmp(o, "--div-bits")) {
            if (int_option(o, v, ISECT_DIV_CYCLES_MIN, ISECT_DIV_CYCLES, "", &a->div_bits)) return EXIT_USAGE;
        } else if (!strcmp(o, "--method")) {
            if (isect_method_parse(v, &a->method))
                return fail(EXIT_USAGE, "--method '%s': expected paper or watertight", v ? v : "");
        } else if (!strcmp(o, "--link-latency")) {
            if (int_option(o, v, TM3_LINK_LATENCY_MIN, TM3_LINK_LATENCY_MAX, " (cycles)", &a->link_latency))
                return EXIT_USAGE;
        } else if (!strcmp(o, "--placement")) {
            unsigned proc[TM3_NUM_CHIPS];
            char why[256];
            if (!v || tm3_placement_parse(v, proc, why, sizeof why))
                return fail(EXIT_USAGE, "--placement: %s", v ? why : "needs per-chip, one or a list such as 0,0,1,1");
            a->placement = v;
        } else if (!strcmp(o, "--quantum")) {
            if (int_option(o, v, 0, TM3_SYNC_QUANTUM_MAX, " (cycles; 0 = exact)", &a->quantum)) return EXIT_USAGE;
            a->quantum_given = 1;
        } else if (!strcmp(o, "--leaf-target")) {
            if (int_option(o, v, 1, TM3_SCENE_MAX_TRIS, " (triangles per leaf)", &a->leaf_target)) return EXIT_USAGE;
            set_leaf = 1;
        } else if (!strcmp(o, "--tile-rows")) {
            if (int_option(o, v, 1, TM3_IMAGE_MAX_DIM, "", &a->tile_rows)) return EXIT_USAGE;
        } else {
            takes = 0;
            if (!strcmp(o, "--no-reference")) a->reference = 0;
            else if (!strcmp(o, "--quiet") || !strcmp(o, "-q")) a->quiet = 1;
            else if (!strcmp(o, "--progress")) a->progress = 1;
            else if (o[0] == '-' && o[1]) return fail(EXIT_USAGE, "unknown option '%s'", o);
            else if (a->scene) return fail(EXIT_USAGE, "more than one scene given ('%s' and '%s')", a->scene, o);
            else a->scene = o;
        }
        i += takes;
    }
    if (!a->scene) return fail(EXIT_USAGE, "no scene given (a built-in name or a mesh file)");
    if (a->trace_filter && !a->trace) return fail(EXIT_USAGE, "--trace-filter needs --trace FILE");
    if (a->profile->isect_pipes && a->requested == LEVEL_CYCLE)
        return fail(EXIT_USAGE, "--fidelity cycle models the prototype's datapath; --profile enhanced runs fast");
    if (a->method == TM3_METHOD_WATERTIGHT && a->requested == LEVEL_CYCLE)
        return fail(EXIT_USAGE, "--method watertight has no cycle-stepped model; use --fidelity fast (the same "
                    "cycles by formula)");
    if (a->requested == LEVEL_UNTIMED && a->quantum_given)
        return fail(EXIT_USAGE, "--quantum applies to timed runs; --fidelity untimed models no time (use --fidelity "
                    "fast with --quantum)");
    /* auto: the cheapest level that gives what was asked for */
    a->level = a->requested;
    if (a->requested == LEVEL_AUTO) {
        a->level = LEVEL_FAST;
        if (a->stats) a->level_why = "auto: --stats asks for the board's timing";
        else if (a->trace) a->level_why = "auto: --trace asks for the cycles of the board's traffic";
        else if (a->quantum_given) a->level_why = "auto: --quantum applies to timed runs";
        else {
            a->level = LEVEL_UNTIMED;
            a->level_why = "auto: only an image was asked for; --stats or --fidelity fast gives the board's cycles";
        }
    }
    a->fidelity = a->level == LEVEL_CYCLE ? TM3_FIDELITY_CYCLE : TM3_FIDELITY_FAST;
    if (!set_controllers) a->controllers = a->profile->controllers;
    if (!a->hierarchy && (set_traversal || set_controllers || set_leaf))
        return fail(EXIT_USAGE, "%s applies to the hierarchy unit; it means nothing with --hierarchy off",
                    set_traversal ? "--traversal" : set_controllers ? "--controllers" : "--leaf-target");
    if (a->out && a->stats && !strcmp(a->out, a->stats))
        return fail(EXIT_USAGE, "-o and --stats name the same file '%s'", a->out);
    return 0;
}

/* ---- output files ----------------------------------------------------------------- */

/* Can a file be created at path?  0, or -1 with the reason in err. */
static int check_writable(const char *path, char *err, size_t errlen)
{
    struct stat st;
    if (stat(path, &st) == 0 && S_ISDIR(st.st_mode)) {
        snprintf(err, errlen, "cannot write '%s': it is a directory", path);
        return -1;
    }
    return outpath_dir_writable(path, err, errlen);
}

/* A finite number, or null. */
static void json_num(FILE *f, double v)
{
    if (isfinite(v)) fprintf(f, "%.9g", v);
    else fputs("null", f);
}

/* ---- scene and camera --------------------------------------------------------------- */

/* Load the built-in scene or the mesh file; 0, or an exit status after a message. */
static int load_scene_arg(struct render_job *j)
{
    char err[1024];
    if (cli_load_scene_warned("tm3 render", j->a.scene, &j->mesh, &j->scam, &j->builtin, &j->mrep, err,
                              sizeof err) != 0)
        return fail(EXIT_FAIL, "%s", err);
    return 0;
}

/* The view in scene units: --camera, the built-in scene's camera, or one that
 * frames a file's bounds; 0, or an exit status after a message. */
static int make_view(struct render_job *j)
{
    struct render_view *v = &j->view;
    cli_make_view(j->a.camera, &j->mesh, &j->scam, j->builtin, j->a.width, j->a.height, v);
    /* Ray origins are 28-bit world points like vertices: the scene is scaled down
     * (coarser quantisation) as far as it takes to bring the eye inside the world. */
    j->fill = scene_fill_to_include(&j->mesh, (const double(*)[3])v->eye, 1, 1.0);
    if (!(j->fill >= MIN_FILL))
        return fail(j->a.camera ? EXIT_USAGE : EXIT_FAIL,
                    "%s%s%s: the eye is so far from the scene that the board's 28-bit world would hold the "
                    "scene at only %.2g of its normal scale (at least 1/%.0f); move the eye closer",
                    j->a.camera ? "--camera '" : "", j->a.camera ? j->a.camera : "", j->a.camera ? "'" : "", j->fill,
                    1.0 / MIN_FILL);
    return 0;
}

/* The board's fixed-point camera for the compiled world. */
static int make_camera(struct render_job *j)
{
    char err[512];
    if (render_camera(&j->geom->world, &j->view, &j->cam, err, sizeof err) == 0) {
        j->cam.dir_bits = j->a.dir_bits;
        return 0;
    }
    if (j->a.camera) return fail(EXIT_USAGE, "--camera '%s': %s", j->a.camera, err);
    return fail(EXIT_FAIL, "the camera of '%s': %s", j->a.scene, err);
}

/* Compile the mesh for the chosen mode and build the shading table. */
static int compile_scene(struct render_job *j)
{
    char err[1024];
    if (j->a.hierarchy) {
        struct scene_opts so = scene_opts_default();
        so.fill = j->fill;
        so.watertight = j->a.watertight;
        struct hier_opts ho = hier_opts_default();
        ho.leaf_target = j->a.leaf_target;
        int rc = hier_build(&j->mesh, &so, &ho, &j->hier, err, sizeof err);
        if (rc != HIER_OK) return fail(EXIT_FAIL, "'%s': %s", j->a.scene, err);
        j->have_hier = 1;
        j->geom = &j->hier.geometry;
        j->tri_order = j->hier.tri_order;
    } else {
        struct scene_opts so = scene_opts_default();
        so.fill = j->fill;
        so.watertight = j->a.watertight;
        if (scene_compile(&j->mesh, &so, &j->img, err, sizeof err) != SCENE_OK)
            return fail(EXIT_FAIL, "'%s': %s", j->a.scene, err);
        j->have_img = 1;
        j->geom = &j->img;
        j->tri_order = NULL;
    }
    if (j->geom->stats.unsnapped_triangles)
        fprintf(stderr, "tm3 render: %s: warning: %u triangles no longer fit once snapped (crack-free) and keep "
                        "the per-triangle rounding, so their edges may crack; move the eye closer to the scene\n",
                j->a.scene, j->geom->stats.unsnapped_triangles);
    if (render_shade_table_build(&j->mesh, j->tri_order, j->geom->stats.triangles, RENDER_DEFAULT_RGB, &j->shade,
                                 err, sizeof err) != 0)
        return fail(EXIT_FAIL, "shading table: %s", err);
    return 0;
}

/* ---- progress ------------------------------------------------------------------------ */

struct progress {
    double t0, last;
    int enabled, tty, shown;
};

/* The bar: after the first second, on a terminal redrawn in place, else a line a
 * second; pixels done of all (the board's count of eye rays with results, read
 * while a tile runs) and the time left at the rate so far. */
static void progress_cb(void *ctx, uint64_t done, uint64_t total)
{
    struct progress *p = ctx;
    double t = now_s(), dt = t - p->t0;
    if (!p->enabled || dt < PROGRESS_AFTER_S) return;
    if (!p->tty && p->shown && t - p->last < 1.0 && done != total) return;
    double frac = total ? (double)done / (double)total : 1.0;
    int n = (int)(frac * PROGRESS_BAR + 0.5);
    char bar[PROGRESS_BAR + 1], eta[48] = "";
    for (int i = 0; i < PROGRESS_BAR; i++) bar[i] = i < n ? '#' : '.';
    bar[PROGRESS_BAR] = 0;
    if (done > 0 && done < total) snprintf(eta, sizeof eta, ", about %.0f s left", dt * (1.0 - frac) / frac + 0.5);
    fprintf(stderr, "%srender [%s] %3.0f%%  %llu/%llu pixels  %.1f s%s%s", p->tty ? "\r" : "", bar, frac * 100,
            (unsigned long long)done, (unsigned long long)total, dt, eta, p->tty ? "\033[K" : "\n");
    fflush(stderr);
    p->shown = 1;
    p->last = t;
}

static void progress_end(struct progress *p)
{
    if (p->shown && p->tty) fputc('\n', stderr);
}

/* ---- the render ------------------------------------------------------------------------- */

/* Open the board, render, read the pids and the clock. */
static int run_board(struct render_job *j, const char *board, int timeout_ms, uint32_t pids[TM3_NUM_CHIPS],
                     uint32_t *clock_hz, double *wall)
{
    char err[1024];
    int drv_timeout = timeout_ms > 0 ? timeout_ms : TM3DRV_TIMEOUT_DEFAULT_MS;
    const char *emu_args[] = {"--placement", j->a.placement, NULL};
    if (board && j->a.placement)
        return fail(EXIT_USAGE, "--placement places the chips of the embedded board; a standing board (--board) "
                                "keeps the placement its tm3emu was started with");
    j->d = board ? tm3drv_open(board, drv_timeout, err, sizeof err)
                 : tm3drv_open_embedded_args(NULL, j->a.placement ? emu_args : NULL, drv_timeout, err, sizeof err);
    if (!j->d) return fail(EXIT_FAIL, "%s", err);
    if (tm3drv_num_chips(j->d) < TM3_NUM_CHIPS)
        return fail(EXIT_FAIL, "the board has %u chips; a render needs %u", tm3drv_num_chips(j->d), TM3_NUM_CHIPS);
    if (tm3drv_read32(j->d, TM3_REG_CLOCK_HZ, clock_hz) != 0) return fail(EXIT_FAIL, "%s", tm3drv_errmsg(j->d));
    /* the board counts cycles; the profile says how long one is */
    if (j->a.profile->clock_hz) *clock_hz = j->a.profile->clock_hz;

    struct render_opts o = render_opts_default();
    o.fidelity = j->a.fidelity;
    o.isect_div_bits = j->a.div_bits;
    o.isect_method = j->a.method;
    o.isect_pipes = j->a.profile->isect_pipes;
    o.isect_read_cycles = j->a.profile->isect_read_cycles;
    o.timeout_ms = timeout_ms > 0 ? timeout_ms : NO_TIMEOUT_MS;
    o.shade = &j->shade;
    double ldir[3];
    render_default_light(&j->view, ldir);
    if (render_light_pack(ldir, &o.light) != 0) return fail(EXIT_FAIL, "the camera gives no light direction");
    uint32_t rows = j->a.tile_rows ? j->a.tile_rows : (j->view.height + DEFAULT_TILES - 1) / DEFAULT_TILES;
    o.tile_rows = rows;
    if (j->a.hierarchy &&
        render_hier_attach(&j->rh, &j->hier, j->a.traversal, j->a.controllers, &o, err, sizeof err) != 0)
        return fail(EXIT_FAIL, "hierarchy: %s", err);
    struct progress p = {.t0 = now_s(), .enabled = j->a.progress || isatty(2), .tty = isatty(2)};
    o.progress = progress_cb;
    o.progress_ctx = &p;
    /* The link latency before the trace starts, so that its header names the
     * latency the runs have; render_run writes it again and reads it back. */
    o.link_latency = j->a.link_latency;
    if (o.link_latency) {
        if (render_link_latency_set(j->d, o.link_latency, &j->latency_was, err, sizeof err) != 0)
            return fail(EXIT_FAIL, "--link-latency %u: %s", o.link_latency, err);
        j->latency_set = 1;
    }
    /* The decoupling window likewise (0 written too: exact, whatever the board had). */
    o.quantum = j->a.quantum;
    if (j->a.quantum_given) {
        if (render_quantum_set(j->d, j->a.quantum, &j->quantum_was, err, sizeof err) != 0)
            return fail(EXIT_FAIL, "--quantum %u: %s", j->a.quantum, err);
        j->quantum_set = 1;
    }
    /* Timed or untimed: written on every board that has the register (a timed
     * render is timed whatever the board had), and put back on a standing board. */
    o.untimed = j->a.level == LEVEL_UNTIMED;
    if (o.untimed || (tm3drv_features(j->d) & TM3_FEAT_UNTIMED)) {
        if (render_untimed_set(j->d, o.untimed, &j->untimed_was, err, sizeof err) != 0)
            return fail(EXIT_FAIL, "--fidelity %s: %s", level_names[j->a.level], err);
        j->untimed_set = 1;
    }
    struct trace_opts to = {0};
    struct trace_session *ts = NULL;
    if (j->a.trace && ((j->a.trace_filter && trace_opts_parse(&to, j->a.trace_filter, err, sizeof err)) ||
                       !(ts = trace_session_begin(j->d, j->a.trace, &to, err, sizeof err))))
        return fail(EXIT_FAIL, "--trace: %s", err);
    double t0 = now_s();
    int rc = render_run(j->d, j->geom, &j->cam, &o, &j->res, err, sizeof err);
    *wall = now_s() - t0;
    progress_end(&p);
    char terr[512];
    int trc = ts ? trace_session_end(ts, NULL, terr, sizeof terr) : 0;
    if (rc != 0) return fail(EXIT_FAIL, "%s", err);
    if (trc != 0) return fail(EXIT_FAIL, "--trace: %s", terr);
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        struct tm3_chip_info ci;
        if (tm3drv_chip_info(j->d, c, &ci) != 0) return fail(EXIT_FAIL, "%s", tm3drv_errmsg(j->d));
        pids[c] = ci.pid;
    }
    return 0;
}

struct render_numbers {
    uint32_t pids[TM3_NUM_CHIPS];
    uint32_t clock_hz;
    double wall, ref_seconds, total_seconds;
    uint64_t mismatched, hits;
    int have_ref;
    uint64_t depth_pixels;                  /* pixels where board and reference hit the same triangle */
    double depth_err_mean, depth_err_max;   /* relative eye-distance error over them */
    /* The mismatch split (reftrace_split) against the reference through the pixel
     * centres (sp) and against the reference traced along the board's own quantised
     * eye rays (qsp); ray_format: pixels where those two references differ. */
    struct reftrace_split sp, qsp;
    uint64_t ray_format;
    int paper_rule_shows;                   /* the paper traversal drops nearer hits on > 0.5 % */
};

/* Share of the pixels above which the summary names --traversal exact (issue 14). */
#define PAPER_RULE_WARN_SHARE 0.005

/* The board's distance from the eye to its hit at pixel (x, y) in scene units
 * (t is Q15.16 in units of the ray's |d|), or NAN for a miss. */
static double board_distance(const struct render_job *j, uint32_t x, uint32_t y, const struct tm3_hit *h)
{
    struct tm3_ray ray;
    if (!h->hit || tm3_camera_ray(&j->cam, x, y, &ray) != 0) return NAN;
    double dl = sqrt((double)ray.d[0] * ray.d[0] + (double)ray.d[1] * ray.d[1] + (double)ray.d[2] * ray.d[2]);
    return h->t / 65536.0 * dl / j->geom->world.scale;
}

/* Depth error against the reference over the pixels where both found the same
 * triangle: mean and largest |board - ref| / ref of the eye distance. */
static void depth_error(const struct render_job *j, const double *ref_t, struct render_numbers *nb)
{
    double sum = 0, max = 0;
    uint64_t k = 0;
    for (uint32_t y = 0; y < j->view.height; y++)
        for (uint32_t x = 0; x < j->view.width; x++) {
            size_t i = (size_t)y * j->view.width + x;
            const struct tm3_hit *h = &j->mesh_hits[i];
            double o[3], d[3];
            if (!h->hit || j->ref_ids[i] != h->tri_id || reftrace_view_ray(&j->view, x, y, o, d) != 0) continue;
            double ref = ref_t[i] * sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
            double got = board_distance(j, x, y, h);
            if (!(ref > 0) || !isfinite(got)) continue;
            double e = fabs(got - ref) / ref;
            sum += e;
            if (e > max) max = e;
            k++;
        }
    nb->depth_pixels = k;
    nb->depth_err_mean = k ? sum / (double)k : NAN;
    nb->depth_err_max = k ? max : NAN;
}

/* 1 when the board's own arithmetic over every record (render_reference_pixel_method,
 * bit-exact with FPGA 0) finds a hit nearer than the board's at pixel (x, y): the
 * hierarchy's traversal rule dropped it, no crack did. */
static int board_rule_loss(const struct render_job *j, uint32_t x, uint32_t y, const struct tm3_hit *board)
{
    if (!j->a.hierarchy || j->a.traversal != TM3_TRAVERSAL_PAPER) return 0; /* then the board is the nearest */
    struct isect_widths w = isect_widths_divider(j->a.div_bits);
    struct tm3_hit all;
    render_reference_pixel_method(j->geom, &j->cam, &w, j->a.method, x, y, &all);
    return all.hit && (!board->hit || all.t < board->t);
}

/* Split the mismatch (docs/render.md, "Error figures"): against the pixel-centre
 * reference (ids j->ref_ids, t ref_t in units of the ray's |d|) and against the
 * reference traced along the board's own quantised eye rays.  Ties are other
 * triangles at the same eye distance within the formats' resolution: twice the
 * compile's largest vertex error plus 2 world units (eye point, t step), and for
 * the pixel-centre rays 2^(1 - dir_bits) of the distance (the direction format).
 * Where either disagrees, the reference's rays half a pixel around tell an outline
 * from the inside of a surface (holes, see-through), and the board's arithmetic
 * over every record a traversal loss from a crack. */
static int split_mismatch(struct render_job *j, const struct reftrace *rt, const double *ref_t,
                          struct render_numbers *nb)
{
    size_t n = (size_t)j->view.width * j->view.height;
    uint32_t *bid = malloc(n * sizeof *bid), *qid = malloc(n * sizeof *qid);
    double *bd = malloc(n * sizeof *bd), *rd = malloc(n * sizeof *rd), *qd = malloc(n * sizeof *qd);
    double *ring = malloc(n * sizeof *ring), *qring = malloc(n * sizeof *qring);
    uint8_t *loss = calloc(n ? n : 1, 1), *own = malloc(n ? n : 1);
    if (!bid || !qid || !bd || !rd || !qd || !ring || !qring || !loss || !own) {
        free(bid), free(qid), free(bd), free(rd), free(qd), free(ring), free(qring), free(loss), free(own);
        return fail(EXIT_FAIL, "out of memory for the reference comparison");
    }
    const struct scene_world *w = &j->geom->world;
    nb->ray_format = 0;
    for (uint32_t y = 0; y < j->view.height; y++)
        for (uint32_t x = 0; x < j->view.width; x++) {
            size_t i = (size_t)y * j->view.width + x;
            const struct tm3_hit *h = &j->mesh_hits[i];
            bid[i] = h->hit ? h->tri_id : REFTRACE_MISS;
            bd[i] = board_distance(j, x, y, h);
            double o[3], d[3];
            rd[i] = reftrace_view_ray(&j->view, x, y, o, d) == 0 ? ref_t[i] * sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                                                                : INFINITY;
            struct tm3_ray ray;
            double qo[3] = {0, 0, 0}, qv[3] = {0, 0, 0};
            qid[i] = REFTRACE_MISS;
            qd[i] = INFINITY;
            if (tm3_camera_ray(&j->cam, x, y, &ray) == 0) {
                double t;
                for (int k = 0; k < 3; k++) {
                    qo[k] = w->center[k] + ((double)ray.o[k] - SCENE_WORLD_CENTER) / w->scale;
                    qv[k] = ray.d[k];
                }
                qid[i] = reftrace_ray(rt, qo, qv, &t, NULL, NULL);
                qd[i] = t * sqrt(qv[0] * qv[0] + qv[1] * qv[1] + qv[2] * qv[2]);
            }
            nb->ray_format += qid[i] != j->ref_ids[i];
            ring[i] = qring[i] = INFINITY;
            if (bid[i] == j->ref_ids[i] && bid[i] == qid[i]) continue;
            /* Rays around: along the board's own ray as far off as the vertex error
             * (four vertex errors and the eye's rounding, at the hit's distance) can
             * move an outline; around the pixel centre that plus the direction
             * format's error (up to sqrt 3 * 2^(2 - dir_bits) rad). */
            double at = isfinite(qd[i]) ? qd[i] : isfinite(rd[i]) ? rd[i] : bd[i];
            double aq = (4 * j->geom->stats.max_quant_error + 4) / w->scale / at;
            if (qid[i] != bid[i]) qring[i] = reftrace_ring(rt, qo, qv, aq);
            if (j->ref_ids[i] != bid[i]) ring[i] = reftrace_ring(rt, o, d, aq + 2 * sqrt(3.0) * ldexp(1.0, 2 - (int)j->a.dir_bits));
            /* a board hit behind a surface all around: was it the traversal's? */
            if (h->hit && ((isfinite(ring[i]) && rd[i] < bd[i]) || (isfinite(qring[i]) && qd[i] < bd[i])))
                loss[i] = (uint8_t)board_rule_loss(j, x, y, &j->res.hits[i]);
        }
    double tol = (2 * j->geom->stats.max_quant_error + 2) / w->scale;
    /* holes and see-through against the pixel centres only where the board's own
     * ray, traced exactly, hits nearer (a crack), not where the ray format moved it */
    for (size_t i = 0; i < n; i++) own[i] = qid[i] != REFTRACE_MISS && (bid[i] == REFTRACE_MISS || qd[i] < bd[i] - tol);
    struct reftrace_split_in in = {.board_ids = bid, .board_dist = bd, .ref_ids = j->ref_ids, .ref_dist = rd,
                                   .ring = ring, .rule_loss = loss, .own_ray_nearer = own, .n = n,
                                   .tol_abs = tol, .tol_rel = ldexp(1.0, 1 - (int)j->a.dir_bits)};
    reftrace_split_classes(&in, &nb->sp);
    in.ref_ids = qid;
    in.ref_dist = qd;
    in.ring = qring;
    in.own_ray_nearer = NULL;
    in.tol_rel = 0;
    reftrace_split_classes(&in, &nb->qsp);
    nb->paper_rule_shows = j->a.hierarchy && j->a.traversal == TM3_TRAVERSAL_PAPER &&
                           (double)nb->qsp.reference_nearer > PAPER_RULE_WARN_SHARE * (double)n;
    free(bid), free(qid), free(bd), free(rd), free(qd), free(ring), free(qring), free(loss), free(own);
    return 0;
}

/* The reference's id for every pixel, how many board pixels (in mesh ids) differ,
 * the depth error where they agree, and the mismatch split. */
static int compare_reference(struct render_job *j, struct render_numbers *nb)
{
    size_t n = (size_t)j->view.width * j->view.height;
    char err[512];
    double t0 = now_s();
    struct reftrace *rt;
    if (reftrace_build(&j->mesh, &rt, err, sizeof err) != REFTRACE_OK) return fail(EXIT_FAIL, "reference: %s", err);
    j->ref_ids = malloc(n * sizeof *j->ref_ids);
    double *ref_t = malloc(n * sizeof *ref_t);
    if (!j->ref_ids || !ref_t) {
        free(ref_t);
        reftrace_free(rt);
        return fail(EXIT_FAIL, "out of memory for the reference image");
    }
    int rc = reftrace_view_t(rt, &j->view, j->ref_ids, ref_t, err, sizeof err);
    if (rc != REFTRACE_OK) {
        reftrace_free(rt);
        free(ref_t);
        return fail(EXIT_FAIL, "reference: %s", err);
    }
    nb->mismatched = (uint64_t)llround(reftrace_mismatch(j->ref_ids, j->mesh_hits, n) * (double)n); /* exact: k/n*n */
    depth_error(j, ref_t, nb);
    rc = split_mismatch(j, rt, ref_t, nb);
    reftrace_free(rt);
    free(ref_t);
    nb->ref_seconds = now_s() - t0;
    return rc;
}

/* Write the image (with the EXR data channels); image_write leaves nothing on failure. */
static int write_image(struct render_job *j)
{
    size_t n = (size_t)j->view.width * j->view.height;
    uint32_t *id = malloc(n * sizeof *id);
    float *t = malloc(n * sizeof *t), *u = malloc(n * sizeof *u), *v = malloc(n * sizeof *v);
    int rc = EXIT_FAIL;
    if (!id || !t || !u || !v) {
        fail(EXIT_FAIL, "out of memory for the image channels");
        goto out;
    }
    for (uint32_t y = 0; y < j->view.height; y++)
        for (uint32_t x = 0; x < j->view.width; x++) {
            size_t i = (size_t)y * j->view.width + x;
            const struct tm3_hit *h = &j->mesh_hits[i];
            double dist = board_distance(j, x, y, h);
            if (!(dist >= 0)) {
                id[i] = IMAGE_ID_MISS;
                t[i] = u[i] = v[i] = NAN;
                continue;
            }
            id[i] = h->tri_id;
            t[i] = (float)dist;
            /* Q1.30 on the record's vertices; in the face's order as loaded */
            double fu, fv;
            render_hit_face_uv(j->geom, &j->res.hits[i], &fu, &fv);
            u[i] = (float)fu;
            v[i] = (float)fv;
        }
    struct image img = {.width = j->view.width, .height = j->view.height, .rgb = j->res.rgb,
                        .tri_id = id, .t = t, .u = u, .v = v};
    char err[1024];
    if (image_write(j->a.out, &img, err, sizeof err) != IMAGE_OK) {
        fail(EXIT_FAIL, "%s", err);
        goto out;
    }
    rc = 0;
out:
    free(id);
    free(t);
    free(u);
    free(v);
    return rc;
}


/* The stats JSON into a temporary file beside the target (renamed at the very end). */
static uint64_t image_hash(const struct render_job *j);

/* The chips' synchronisation counters (registers SYNC_STEPS .. RUN_CPU_NS, summed
 * over the tiles by render_run): sums over the chips, per-request steps, and each
 * chip's seconds, null for a chip that took no part; all null for a board
 * without TM3_FEAT_RUN_STATS. */
static void write_stats_sync(FILE *f, const struct render_result *r)
{
    uint64_t steps = 0, waits = 0, sleeps = 0;
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        steps += r->chip_runs[c].sync_steps;
        waits += r->chip_runs[c].sync_waits;
        sleeps += r->chip_runs[c].sync_sleeps;
    }
    if (r->have_chip_runs)
        fprintf(f, ",\"sync_steps\":%" PRIu64 ",\"sync_waits\":%" PRIu64 ",\"sync_sleeps\":%" PRIu64, steps, waits,
                sleeps);
    else
        fputs(",\"sync_steps\":null,\"sync_waits\":null,\"sync_sleeps\":null", f);
    fputs(",\"sync_steps_per_request\":", f);
    json_num(f, r->have_chip_runs && r->have_isect_stats && r->isect_requests
                    ? (double)steps / (double)r->isect_requests : NAN);
    static const char *const keys[3] = {"chip_work_seconds", "chip_sync_seconds", "chip_cpu_seconds"};
    for (unsigned k = 0; k < 3; k++) {
        fprintf(f, ",\"%s\":", keys[k]);
        if (!r->have_chip_runs) {
            fputs("null", f);
            continue;
        }
        for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
            const struct tm3drv_run_stats *s = &r->chip_runs[c];
            uint64_t ns = k == 0 ? s->work_ns : k == 1 ? s->sync_ns : s->cpu_ns;
            fputs(c ? "," : "[", f);
            json_num(f, r->chips_in_runs >> c & 1 ? (double)ns / 1e9 : NAN);
        }
        fputs("]", f);
    }
}

/* The mismatch split and the comparison along the board's own rays (split_mismatch);
 * null without a reference. */
static void write_stats_split(FILE *f, const struct render_numbers *nb, size_t n)
{
    static const char *const pre[2] = {"", "quantised_ray_"};
    for (int q = 0; q < 2; q++) {
        const struct reftrace_split *s = q ? &nb->qsp : &nb->sp;
        if (q) {
            fputs(",\"quantised_ray_mismatched_pixels\":", f);
            if (nb->have_ref) fprintf(f, "%" PRIu64, s->mismatched);
            else fputs("null", f);
        }
        const char *keys[8] = {"silhouette_board_only_pixels", "silhouette_reference_only_pixels", "hole_pixels",
                               "reference_hole_pixels", "tie_pixels", "see_through_pixels", "real_error_pixels",
                               "reference_nearer_pixels"};
        uint64_t v[8] = {s->board_only, s->reference_only, s->hole, s->reference_hole, s->tie, s->see_through,
                         s->real, s->reference_nearer};
        for (int k = 0; k < 8; k++) {
            fprintf(f, ",\"%s%s\":", pre[q], keys[k]);
            if (nb->have_ref) fprintf(f, "%" PRIu64, v[k]);
            else fputs("null", f);
        }
        fprintf(f, ",\"%serror_vs_reference\":", pre[q]);
        json_num(f, nb->have_ref && n ? (double)(s->mismatched - s->tie) / (double)n : NAN);
    }
    fputs(",\"ray_format_pixels\":", f);
    if (nb->have_ref) fprintf(f, "%" PRIu64, nb->ray_format);
    else fputs("null", f);
    fprintf(f, ",\"paper_rule_warning\":%s", nb->have_ref && nb->paper_rule_shows ? "true" : "false");
}

static int write_stats_tmp(struct render_job *j, const struct render_numbers *nb)
{
    const struct render_result *r = &j->res;
    const char *slash = strrchr(j->a.stats, '/');
    int dirlen = slash ? (int)(slash - j->a.stats + 1) : 0;
    snprintf(j->stats_tmp, sizeof j->stats_tmp, "%.*s.%s.tmp-%ld", dirlen, j->a.stats,
             slash ? slash + 1 : j->a.stats, (long)getpid());
    int fd = open(j->stats_tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0) {
        int e = errno;
        j->stats_tmp[0] = 0;
        return fail(EXIT_FAIL, "cannot write '%s': %s", j->a.stats, strerror(e));
    }
    FILE *f = fdopen(fd, "w");
    if (!f) {
        close(fd);
        return fail(EXIT_FAIL, "cannot write '%s': %s", j->a.stats, strerror(errno));
    }
    size_t n = (size_t)j->view.width * j->view.height;
    fputs("{\"scene\":", f);
    cli_json_str(f, j->a.scene);
    fprintf(f, ",\"triangles\":%" PRIu32 ",\"width\":%" PRIu32 ",\"height\":%" PRIu32, j->mesh.ntris,
            j->view.width, j->view.height);
    int timed = j->a.level != LEVEL_UNTIMED; /* untimed: every count of cycles is null */
    if (timed)
        fprintf(f, ",\"cycles\":%" PRIu64 ",\"run_cycles\":%" PRIu64, r->jig_cycles, r->run_cycles);
    else
        fputs(",\"cycles\":null,\"run_cycles\":null", f);
    fprintf(f, ",\"clock_hz\":%" PRIu32, nb->clock_hz);
    fputs(",\"hw_seconds\":", f);
    json_num(f, timed && nb->clock_hz ? (double)r->jig_cycles / nb->clock_hz : NAN);
    fputs(",\"wall_seconds\":", f);
    json_num(f, nb->wall);
    fputs(",\"reference_seconds\":", f);
    json_num(f, nb->have_ref ? nb->ref_seconds : NAN);
    fputs(",\"total_seconds\":", f);
    json_num(f, nb->total_seconds);
    fputs(",\"triangle_tests\":", f);
    if (r->have_triangle_tests) fprintf(f, "%" PRIu64, r->triangle_tests);
    else fputs("null", f);
    fputs(",\"node_tests\":", f);
    if (r->have_node_tests) fprintf(f, "%" PRIu64, r->node_tests);
    else fputs("null", f);
    fputs(",\"datapath_busy_cycles\":", f);
    if (timed && r->have_isect_stats) fprintf(f, "%" PRIu64, r->isect_busy_cycles);
    else fputs("null", f);
    /* the hierarchy unit's own counters (docs/hierarchy.md); null in brute force, and
     * those of timing (handovers, bubbles) null untimed */
    if (j->a.hierarchy && timed)
        fprintf(f, ",\"leaf_tests\":%" PRIu64 ",\"token_handovers\":%" PRIu64 ",\"datapath_bubbles\":%" PRIu64,
                j->rh.stats[TM3_HS_LEAF_TESTS], j->rh.stats[TM3_HS_HANDOVERS], j->rh.isect_idle_cycles);
    else if (j->a.hierarchy)
        fprintf(f, ",\"leaf_tests\":%" PRIu64 ",\"token_handovers\":null,\"datapath_bubbles\":null",
                j->rh.stats[TM3_HS_LEAF_TESTS]);
    else
        fputs(",\"leaf_tests\":null,\"token_handovers\":null,\"datapath_bubbles\":null", f);
    fputs(",\"datapath_utilization\":", f);
    double pipes = j->a.profile->isect_pipes ? j->a.profile->isect_pipes : 1;
    json_num(f, timed && r->have_isect_stats && r->jig_cycles
                    ? (double)r->isect_busy_cycles / (pipes * (double)r->jig_cycles) : NAN);
    fputs(",\"mismatch_vs_reference\":", f);
    json_num(f, nb->have_ref ? (double)nb->mismatched / (double)n : NAN);
    fputs(",\"depth_error_mean\":", f);
    json_num(f, nb->have_ref ? nb->depth_err_mean : NAN);
    fputs(",\"depth_error_max\":", f);
    json_num(f, nb->have_ref ? nb->depth_err_max : NAN);
    fputs(",\"mismatched_pixels\":", f);
    if (nb->have_ref) fprintf(f, "%" PRIu64, nb->mismatched);
    else fputs("null", f);
    write_stats_split(f, nb, n);
    fprintf(f, ",\"hit_pixels\":%" PRIu64 ",\"pixels\":%zu", nb->hits, n);
    mesh_report_json(&j->mrep, f);
    fprintf(f, ",\"degenerate_after_quantisation\":%" PRIu32, j->geom->stats.degenerate);
    fprintf(f, ",\"rounding\":\"%s\",\"watertight\":%s,\"split_vertices\":%" PRIu32 ",\"snapped_vertices\":%" PRIu32
               ",\"unsnapped_triangles\":%" PRIu32 ",\"max_quant_error\":",
            cli_rounding_name(j->a.watertight), j->a.watertight ? "true" : "false", j->geom->stats.split_vertices, j->geom->stats.snapped_vertices,
            j->geom->stats.unsnapped_triangles);
    json_num(f, j->geom->stats.max_quant_error);
    fprintf(f, ",\"fpga_pids\":[%" PRIu32 ",%" PRIu32 ",%" PRIu32 ",%" PRIu32 "]", nb->pids[0], nb->pids[1],
            nb->pids[2], nb->pids[3]);
    unsigned proc[TM3_NUM_CHIPS];
    char placement[32];
    tm3_placement_from_pids(nb->pids, proc);
    tm3_placement_name(proc, placement, sizeof placement);
    fprintf(f, ",\"placement\":\"%s\",\"chip_processes\":%u", placement, tm3_placement_procs(proc));
    fprintf(f, ",\"hierarchy\":%s", j->a.hierarchy ? "true" : "false");
    if (j->a.hierarchy)
        fprintf(f, ",\"traversal\":\"%s\",\"controllers\":%" PRIu32 ",\"nodes\":%" PRIu32,
                j->a.traversal == TM3_TRAVERSAL_EXACT ? "exact" : "paper", j->a.controllers, j->hier.node_count);
    else
        fputs(",\"traversal\":null,\"controllers\":null,\"nodes\":null", f);
    fputs(",\"fill\":", f);
    json_num(f, j->fill);
    fprintf(f, ",\"profile\":\"%s\"", j->a.profile->name);
    fprintf(f, ",\"fidelity\":\"%s\",\"fidelity_requested\":\"%s\",\"tiles\":%" PRIu32, level_names[j->a.level],
            level_names[j->a.requested], r->tiles);
    fprintf(f, ",\"dir_bits\":%" PRIu32 ",\"div_bits\":%" PRIu32, j->a.dir_bits, j->a.div_bits);
    fprintf(f, ",\"method\":\"%s\",\"isect_latency\":%u", isect_method_name(j->a.method),
            isect_method_latency(j->a.method, &(struct isect_widths){.quot_bits = j->a.div_bits}));
    fputs(",\"link_latency\":", f); /* as read back from the board; null if it has no LINK_LATENCY */
    if (r->link_latency) fprintf(f, "%" PRIu32, r->link_latency);
    else fputs("null", f);
    /* as read back from the board, and RUN_LATE summed; null if it has no SYNC_QUANTUM */
    if (r->have_quantum)
        fprintf(f, ",\"quantum\":%" PRIu32 ",\"late_messages\":%" PRIu64, r->quantum, r->late_messages);
    else
        fputs(",\"quantum\":null,\"late_messages\":null", f);
    fprintf(f, ",\"isect_requests\":%" PRIu64 ",\"isect_records\":%" PRIu64, r->isect_requests, r->isect_records);
    write_stats_sync(f, r);
    fprintf(f, ",\"image_hash\":\"%016" PRIx64 "\"", image_hash(j));
    fputs(",\"output\":", f);
    if (j->a.out) cli_json_str(f, j->a.out);
    else fputs("null", f);
    fputs("}\n", f);
    int bad = ferror(f);
    if (fclose(f) != 0) bad = 1;
    if (bad) return fail(EXIT_FAIL, "cannot write '%s': %s", j->a.stats, strerror(errno));
    return 0;
}

/* FNV-1a 64 over every pixel's hit, record id, t, u, v (little-endian words) and,
 * when shaded, its RGB: two renders with the same key gave the same bits. */
static uint64_t image_hash(const struct render_job *j)
{
    uint64_t h = 0xcbf29ce484222325ull;
    size_t n = (size_t)j->view.width * j->view.height;
    for (size_t i = 0; i < n; i++) {
        const struct tm3_hit *p = &j->res.hits[i];
        uint32_t w[5] = {p->hit, p->tri_id, p->t, p->u, p->v};
        for (unsigned k = 0; k < 5; k++)
            for (unsigned b = 0; b < 4; b++) h = (h ^ ((w[k] >> (8 * b)) & 0xffu)) * 0x100000001b3ull;
    }
    if (j->res.rgb)
        for (size_t i = 0; i < 3 * n; i++) h = (h ^ j->res.rgb[i]) * 0x100000001b3ull;
    return h;
}

/* A count with thousands separators. */
static const char *commas(uint64_t v, char buf[32])
{
    char raw[24];
    int n = snprintf(raw, sizeof raw, "%" PRIu64, v), o = 0;
    for (int i = 0; i < n; i++) {
        buf[o++] = raw[i];
        if (i < n - 1 && (n - 1 - i) % 3 == 0) buf[o++] = ',';
    }
    buf[o] = 0;
    return buf;
}

/* What the mismatched pixels are (split_mismatch), for the summary. */
static void print_split(const struct reftrace_split *s, uint64_t ray_format, const struct reftrace_split *q, size_t n)
{
    char b[9][32];
    printf("  Of them %s are holes (the board misses inside a surface the reference hits), %s see-through (the "
           "board's hit lies behind a surface the reference hits all around), %s silhouette (at an outline: %s hit "
           "only on the board, %s only in the reference), %s ties (another triangle at the same depth: not an "
           "error) and %s real errors (another triangle at another depth; the reference's nearer on %s)",
           commas(s->hole, b[0]), commas(s->see_through, b[1]), commas(s->board_only + s->reference_only, b[2]),
           commas(s->board_only, b[3]), commas(s->reference_only, b[4]), commas(s->tie, b[5]), commas(s->real, b[6]),
           commas(s->reference_nearer, b[7]));
    if (s->reference_hole) printf("; on %s the reference has a hole of its own", commas(s->reference_hole, b[8]));
    printf(".  Along the board's own quantised eye rays the reference differs on %s pixels (%.3f%%: %s holes, %s "
           "see-through, %s silhouette, %s ties, %s real errors); the ray format alone moves %s.",
           commas(q->mismatched, b[0]), 100.0 * (double)q->mismatched / (double)n, commas(q->hole, b[1]),
           commas(q->see_through, b[2]), commas(q->board_only + q->reference_only, b[3]), commas(q->tie, b[4]),
           commas(q->real, b[5]), commas(ray_format, b[6]));
}

static void print_summary(const struct render_job *j, const struct render_numbers *nb)
{
    const struct render_result *r = &j->res;
    char b1[32], b2[32], b3[32], b4[32];
    size_t n = (size_t)j->view.width * j->view.height;
    printf("%s: %s triangles, %ux%u pixels, ", j->a.scene, commas(j->mesh.ntris, b1), j->view.width, j->view.height);
    if (j->a.hierarchy)
        printf("bounding hierarchy (%s traversal, %u controller%s, %u nodes)", 
               j->a.traversal == TM3_TRAVERSAL_EXACT ? "exact" : "paper", j->a.controllers,
               j->a.controllers == 1 ? "" : "s", j->hier.node_count);
    else
        printf("brute force");
    int timed = j->a.level != LEVEL_UNTIMED;
    if (timed) printf(", %s fidelity", level_names[j->a.level]);
    else printf(", untimed");
    if (j->a.level_why) printf(" (%s)", j->a.level_why);
    else if (!timed) printf(" (--fidelity untimed: the pixels of a timed run, no cycles)");
    if (!timed && j->a.profile->isect_pipes) printf(", --profile enhanced (it only changes timing: the same image)");
    if (j->a.dir_bits != TM3_DIR_BITS) printf(", %u-bit ray directions", j->a.dir_bits);
    if (j->a.div_bits != ISECT_DIV_CYCLES) printf(", %u-bit divider", j->a.div_bits);
    if (j->a.method != TM3_METHOD_PAPER) printf(", %s intersection method", isect_method_name(j->a.method));
    if (!j->a.watertight) printf(", per-triangle rounding (--rounding per-triangle: cracks can open)");
    if (j->a.link_latency) printf(", %u-cycle link latency", r->link_latency);
    if (timed && r->have_quantum && r->quantum)
        printf(", temporal decoupling, quantum %u cycle%s: %s late message%s, cycles %s", r->quantum,
               r->quantum == 1 ? "" : "s", commas(r->late_messages, b1), r->late_messages == 1 ? "" : "s",
               r->late_messages ? "approximate" : "exact");
    printf(", %u tile%s", r->tiles, r->tiles == 1 ? "" : "s");
    printf(".  ");
    if (timed)
        printf("The board took %s cycles, %.3f ms at %.0f MHz (%.2f s wall); ", commas(r->jig_cycles, b1),
               nb->clock_hz ? (double)r->jig_cycles * 1e3 / nb->clock_hz : 0.0, nb->clock_hz / 1e6, nb->wall);
    else
        printf("The board ran untimed in %.2f s wall; ", nb->wall);
    printf("%s triangle tests", r->have_triangle_tests ? commas(r->triangle_tests, b2) : "?");
    if (j->a.hierarchy) printf(", %s node tests", r->have_node_tests ? commas(r->node_tests, b3) : "?");
    if (timed && r->have_isect_stats && r->jig_cycles)
        printf(", datapath busy %.1f%% of the cycles",
               100.0 * (double)r->isect_busy_cycles / ((j->a.profile->isect_pipes ? j->a.profile->isect_pipes : 1) * (double)r->jig_cycles));
    printf("; %s of %s pixels hit a triangle.  ", commas(nb->hits, b4), commas(n, b1));
    if (nb->have_ref)
        printf("%.3f%% of the pixels (%s) name a different triangle than the double-precision reference.",
               100.0 * (double)nb->mismatched / (double)n, commas(nb->mismatched, b2));
    if (nb->have_ref && nb->mismatched) print_split(&nb->sp, nb->ray_format, &nb->qsp, n);
    if (nb->have_ref && nb->depth_pixels)
        printf("  Where they agree, the eye distance is off by %.2g on average (at most %.2g) of itself.",
               nb->depth_err_mean, nb->depth_err_max);
    if (nb->have_ref && nb->paper_rule_shows)
        printf("  On %.2f%% of the pixels (%s) the reference finds a nearer triangle than the board: the paper's "
               "first-leaf rule (--traversal paper, the default) stops a ray in the first leaf it hits; "
               "--traversal exact finds the nearest hit.",
               100.0 * (double)nb->qsp.reference_nearer / (double)n, commas(nb->qsp.reference_nearer, b3));
    if (!nb->have_ref)
        printf("No reference comparison (--no-reference).");
    if (j->a.out) printf("  Wrote %s", j->a.out);
    if (j->a.stats) printf("%s%s", j->a.out ? " and " : "  Wrote ", j->a.stats);
    printf("%s\n", j->a.out || j->a.stats ? "." : "");
}

static void job_free(struct render_job *j)
{
    if (j->stats_tmp[0]) unlink(j->stats_tmp);
    if (j->d && tm3drv_close(j->d) != 0)
        fputs("tm3 render: warning: the embedded board did not exit in time and was killed\n", stderr);
    free(j->ref_ids);
    free(j->mesh_hits);
    render_result_free(&j->res);
    render_shade_table_free(&j->shade);
    if (j->have_hier) hier_image_free(&j->hier);
    if (j->have_img) scene_image_free(&j->img);
    mesh_free(&j->mesh);
}

int tm3_cmd_render(const char *board, int timeout_ms, int argc, char **argv)
{
    double t_start = now_s();
    struct render_job *j = calloc(1, sizeof *j);
    if (!j) return fail(EXIT_FAIL, "out of memory");
    char err[1024];
    struct render_numbers nb = {0};
    int rc = parse_args(argc, argv, &j->a);
    if (rc == -2) { /* --list-profiles: the render library's table, one JSON object a line */
        for (unsigned i = 0; render_profile_at(i); i++) {
            const struct render_profile *p = render_profile_at(i);
            printf("{\"profile\":\"%s\",\"clock_hz\":%u,\"isect_pipes\":%u,\"isect_read_cycles\":%u,"
                   "\"controllers\":%u}\n", p->name, p->clock_hz ? p->clock_hz : TM3_CLOCK_HZ,
                   p->isect_pipes ? p->isect_pipes : 1, p->isect_read_cycles ? p->isect_read_cycles : 3,
                   p->controllers);
        }
        free(j);
        return 0;
    }
    if (rc < 0) {
        fputs(help_text, stdout);
        free(j);
        return 0;
    }
    if (rc) goto done;
    /* Output paths first: a render can take minutes, a typo should not. */
    if ((j->a.out && check_writable(j->a.out, err, sizeof err)) ||
        (j->a.stats && check_writable(j->a.stats, err, sizeof err)) ||
        (j->a.trace && trace_path_check(j->a.trace, err, sizeof err)) ||
        (j->a.out && image_writable(j->a.out, err, sizeof err) != IMAGE_OK)) {
        rc = fail(EXIT_FAIL, "%s", err);
        goto done;
    }
    if ((rc = load_scene_arg(j)) || (rc = make_view(j)) || (rc = compile_scene(j)) || (rc = make_camera(j))) goto done;
    rc = run_board(j, board, timeout_ms, nb.pids, &nb.clock_hz, &nb.wall);
    /* A standing board gets its link latency, sync quantum and UNTIMED back, for its other clients. */
    if (board && j->latency_set && j->latency_was != j->a.link_latency &&
        tm3drv_write32(j->d, TM3_REG_LINK_LATENCY, j->latency_was) != 0) {
        int r2 = fail(EXIT_FAIL, "could not put the board's link latency back to %u cycles: %s", j->latency_was,
                      tm3drv_errmsg(j->d));
        if (!rc) rc = r2;
    }
    if (board && j->quantum_set && j->quantum_was != j->a.quantum &&
        tm3drv_write32(j->d, TM3_REG_SYNC_QUANTUM, j->quantum_was) != 0) {
        int r2 = fail(EXIT_FAIL, "could not put the board's sync quantum back to %u cycles: %s", j->quantum_was,
                      tm3drv_errmsg(j->d));
        if (!rc) rc = r2;
    }
    if (board && j->untimed_set && j->untimed_was != (j->a.level == LEVEL_UNTIMED) &&
        tm3drv_write32(j->d, TM3_REG_UNTIMED, j->untimed_was) != 0) {
        int r2 = fail(EXIT_FAIL, "could not put the board's UNTIMED register back to %u: %s", j->untimed_was,
                      tm3drv_errmsg(j->d));
        if (!rc) rc = r2;
    }
    if (rc) goto done;

    size_t n = (size_t)j->view.width * j->view.height;
    j->mesh_hits = malloc(n * sizeof *j->mesh_hits);
    if (!j->mesh_hits) {
        rc = fail(EXIT_FAIL, "out of memory");
        goto done;
    }
    for (size_t i = 0; i < n; i++) {
        struct tm3_hit *h = &j->mesh_hits[i];
        *h = j->res.hits[i];
        if (!h->hit) continue;
        if (h->tri_id >= j->geom->stats.triangles) {
            rc = fail(EXIT_FAIL, "the board reports triangle %u at pixel %zu; the scene has %u", h->tri_id, i,
                      j->geom->stats.triangles);
            goto done;
        }
        nb.hits++;
        if (j->tri_order) h->tri_id = j->tri_order[h->tri_id];
    }
    if (j->a.reference) {
        if ((rc = compare_reference(j, &nb))) goto done;
        nb.have_ref = 1;
    }
    nb.total_seconds = now_s() - t_start;
    if (j->a.stats && (rc = write_stats_tmp(j, &nb))) goto done;
    if (j->a.out && (rc = write_image(j))) goto done;
    if (j->a.stats) {
        if (rename(j->stats_tmp, j->a.stats) != 0) {
            rc = fail(EXIT_FAIL, "cannot write '%s': %s", j->a.stats, strerror(errno));
            if (j->a.out) unlink(j->a.out);
            goto done;
        }
        j->stats_tmp[0] = 0;
    }
    if (!j->a.quiet) print_summary(j, &nb);
    rc = 0;
done:
    fflush(stdout);
    job_free(j);
    free(j);
    return rc;
}
