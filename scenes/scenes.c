/*
 * scenes.c - the built-in test scenes of Fender & Rose (2003) §5.1 (see scenes.h
 * and docs/scenes.md).  Each generator computes its exact vertex and triangle
 * counts up front, allocates the mesh once, and appends to it through a small
 * builder that asserts the counts at the end.  Randomness is one splitmix64
 * stream per scene with a fixed seed; arithmetic is double with + - * / sqrt
 * only (all correctly rounded in IEEE 754), rounded to float when stored, so
 * the bits do not depend on the libc's transcendental functions.
 */
#include "scenes.h"

#include <assert.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef __clang__
#pragma STDC FP_CONTRACT OFF /* no fused multiply-add: same bits with or without FMA hardware */
#endif

/* ---- deterministic randomness ------------------------------------------ */

struct rng {
    uint64_t s;
};

/* splitmix64 (Steele, Lea & Flood 2014): one 64-bit output per call. */
static uint64_t rng_next(struct rng *r)
{
    uint64_t z = (r->s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

/* Uniform in [0, 1), 53 bits. */
static double rng_unit(struct rng *r) { return (double)(rng_next(r) >> 11) * 0x1.0p-53; }

/* Uniform in [lo, hi). */
static double rng_range(struct rng *r, double lo, double hi) { return lo + (hi - lo) * rng_unit(r); }

/* ---- mesh builder -------------------------------------------------------- */

struct builder {
    struct mesh *m;
    uint32_t nv, nt;
};

static uint32_t add_vert(struct builder *b, double x, double y, double z)
{
    assert(b->nv < b->m->nverts);
    float *v = b->m->verts[b->nv];
    v[0] = (float)x;
    v[1] = (float)y;
    v[2] = (float)z;
    return b->nv++;
}

static void add_tri(struct builder *b, uint32_t i, uint32_t j, uint32_t k, const double rgb[3])
{
    assert(b->nt < b->m->ntris && i < b->nv && j < b->nv && k < b->nv);
    uint32_t *t = b->m->tris[b->nt];
    t[0] = i;
    t[1] = j;
    t[2] = k;
    for (int c = 0; c < 3; c++) b->m->colors[b->nt][c] = (float)rgb[c];
    b->nt++;
}

/* Quad a b c d, counter-clockwise seen from outside, as triangles (a b c) (a c d). */
static void add_quad(struct builder *b, uint32_t a, uint32_t bb, uint32_t c, uint32_t d, const double rgb[3])
{
    add_tri(b, a, bb, c, rgb);
    add_tri(b, a, c, d, rgb);
}

/* Axis-aligned box lo..hi: 8 vertices, 12 triangles wound outward; top face in top_rgb. */
static void add_box(struct builder *b, const double lo[3], const double hi[3], const double side_rgb[3],
                    const double top_rgb[3])
{
    uint32_t v[8]; /* v[ix + 2 iy + 4 iz] */
    for (int i = 0; i < 8; i++)
        v[i] = add_vert(b, (i & 1) ? hi[0] : lo[0], (i & 2) ? hi[1] : lo[1], (i & 4) ? hi[2] : lo[2]);
    add_quad(b, v[0], v[2], v[3], v[1], side_rgb); /* -z */
    add_quad(b, v[4], v[5], v[7], v[6], top_rgb);  /* +z */
    add_quad(b, v[0], v[1], v[5], v[4], side_rgb); /* -y */
    add_quad(b, v[2], v[6], v[7], v[3], side_rgb); /* +y */
    add_quad(b, v[0], v[4], v[6], v[2], side_rgb); /* -x */
    add_quad(b, v[1], v[3], v[7], v[5], side_rgb); /* +x */
}

/* Box from centre (cx, cy), size (sx, sy) and z range. */
static void add_box_c(struct builder *b, double cx, double cy, double sx, double sy, double z0, double z1,
                      const double side_rgb[3], const double top_rgb[3])
{
    const double lo[3] = {cx - sx / 2, cy - sy / 2, z0}, hi[3] = {cx + sx / 2, cy + sy / 2, z1};
    add_box(b, lo, hi, side_rgb, top_rgb);
}

#define CYL_SIDES 8
#define CYL_TRIS (2 * CYL_SIDES + 2 * (CYL_SIDES - 2)) /* 28 */

/* Closed octagonal prism about a vertical axis: 16 vertices, 28 triangles wound outward. */
static void add_cylinder(struct builder *b, double cx, double cy, double r, double z0, double z1,
                         const double side_rgb[3], const double top_rgb[3])
{
    const double h = sqrt(0.5); /* cos 45 deg, correctly rounded */
    const double c[CYL_SIDES] = {1, h, 0, -h, -1, -h, 0, h};
    const double s[CYL_SIDES] = {0, h, 1, h, 0, -h, -1, -h};
    uint32_t lo[CYL_SIDES], hi[CYL_SIDES];
    for (int k = 0; k < CYL_SIDES; k++) lo[k] = add_vert(b, cx + r * c[k], cy + r * s[k], z0);
    for (int k = 0; k < CYL_SIDES; k++) hi[k] = add_vert(b, cx + r * c[k], cy + r * s[k], z1);
    for (int k = 0; k < CYL_SIDES; k++) {
        int n = (k + 1) % CYL_SIDES;
        add_quad(b, lo[k], lo[n], hi[n], hi[k], side_rgb);
    }
    for (int k = 1; k < CYL_SIDES - 1; k++) {
        add_tri(b, hi[0], hi[k], hi[k + 1], top_rgb);
        add_tri(b, lo[0], lo[k + 1], lo[k], side_rgb);
    }
}

static void set_camera(struct scene_camera *cam, double ex, double ey, double ez, double lx, double ly,
                       double lz, double fov)
{
    if (!cam) return;
    *cam = (struct scene_camera){{ex, ey, ez}, {lx, ly, lz}, {0, 0, 1}, fov};
}

/* mesh_alloc with colours, mapping its failure to a scene status. */
static int alloc_mesh(struct mesh *m, struct builder *b, uint32_t nv, uint32_t nt, char *err, size_t errlen)
{
    int rc = mesh_alloc(m, nv, nt, 1, err, errlen);
    if (rc != MESH_OK) return rc == MESH_E_NOMEM ? SCENE_BUILD_E_NOMEM : SCENE_BUILD_E_ARG;
    *b = (struct builder){m, 0, 0};
    return SCENE_BUILD_OK;
}

/* ---- fractal landscapes ---------------------------------------------------- */

#define LAND_CELLS 160                 /* 160 x 160 cells x 2 = 51,200 triangles */
#define LAND_N (LAND_CELLS + 1)        /* 161 x 161 vertices */
#define LAND_STEP0 32                  /* coarsest lattice: 6 x 6 random heights */

struct land_params {
    uint64_t seed;
    double roughness; /* displacement amplitude kept per halving of the step (0..1) */
    double relief;    /* height of the highest point above the lowest, scene units */
    double sea;       /* fraction of the relief flooded flat by the sea */
};

/* Colour ramp over t = height above the sea / relief above the sea. */
static void land_color(double t, double rgb[3])
{
    static const double stop[][4] = {
        /* t     r     g     b */
        {0.00, 0.78, 0.72, 0.52}, /* beach */
        {0.06, 0.34, 0.58, 0.22}, /* grass */
        {0.35, 0.16, 0.42, 0.16}, /* forest */
        {0.62, 0.46, 0.40, 0.34}, /* rock */
        {0.82, 0.58, 0.55, 0.52}, /* scree */
        {0.90, 0.95, 0.95, 0.97}, /* snow */
        {1.00, 1.00, 1.00, 1.00},
    };
    size_t n = sizeof stop / sizeof stop[0], i = 1;
    if (t < 0) t = 0;
    if (t > 1) t = 1;
    while (i < n - 1 && t > stop[i][0]) i++;
    double f = (t - stop[i - 1][0]) / (stop[i][0] - stop[i - 1][0]);
    for (int c = 0; c < 3; c++) rgb[c] = stop[i - 1][c + 1] + f * (stop[i][c + 1] - stop[i - 1][c + 1]);
}

/* Diamond-square heights on the LAND_N^2 grid, h[j * LAND_N + i], raw (unnormalised). */
static void land_heights(double *h, const struct land_params *p)
{
    struct rng r = {p->seed};
    double amp = 1.0;
    for (int j = 0; j < LAND_N; j += LAND_STEP0)
        for (int i = 0; i < LAND_N; i += LAND_STEP0) h[j * LAND_N + i] = rng_range(&r, -amp, amp);
    for (int s = LAND_STEP0; s >= 2; s /= 2) {
        int half = s / 2;
        amp *= p->roughness;
        /* diamond step: the centre of every s x s square */
        for (int j = half; j < LAND_N; j += s)
            for (int i = half; i < LAND_N; i += s) {
                double a = h[(j - half) * LAND_N + i - half] + h[(j - half) * LAND_N + i + half] +
                           h[(j + half) * LAND_N + i - half] + h[(j + half) * LAND_N + i + half];
                h[j * LAND_N + i] = a / 4 + rng_range(&r, -amp, amp);
            }
        /* square step: every edge midpoint, from its (up to four) axial neighbours */
        for (int j = 0; j < LAND_N; j += half)
            for (int i = ((j / half) % 2 == 0) ? half : 0; i < LAND_N; i += s) {
                double a = 0;
                int n = 0;
                if (i >= half) a += h[j * LAND_N + i - half], n++;
                if (i + half < LAND_N) a += h[j * LAND_N + i + half], n++;
                if (j >= half) a += h[(j - half) * LAND_N + i], n++;
                if (j + half < LAND_N) a += h[(j + half) * LAND_N + i], n++;
                h[j * LAND_N + i] = a / n + rng_range(&r, -amp, amp);
            }
    }
}

/* A heightfield of unit cells centred on the origin, z up, sea flattened, coloured by height. */
static int build_landscape(const struct land_params *p, struct mesh *m, struct scene_camera *cam, char *err,
                           size_t errlen)
{
    struct builder b;
    double *h = malloc((size_t)LAND_N * LAND_N * sizeof *h);
    if (!h) {
        snprintf(err, errlen, "out of memory for the landscape heightfield");
        return SCENE_BUILD_E_NOMEM;
    }
    int rc = alloc_mesh(m, &b, LAND_N * LAND_N, 2 * LAND_CELLS * LAND_CELLS, err, errlen);
    if (rc != SCENE_BUILD_OK) goto done;
    land_heights(h, p);

    double lo = h[0], hi = h[0];
    for (int k = 1; k < LAND_N * LAND_N; k++) {
        if (h[k] < lo) lo = h[k];
        if (h[k] > hi) hi = h[k];
    }
    const double sea = p->sea * p->relief;
    for (int k = 0; k < LAND_N * LAND_N; k++) {
        double z = (h[k] - lo) / (hi - lo) * p->relief;
        h[k] = z < sea ? sea : z;
    }
    for (int j = 0; j < LAND_N; j++)
        for (int i = 0; i < LAND_N; i++)
            add_vert(&b, i - LAND_CELLS / 2, j - LAND_CELLS / 2, h[j * LAND_N + i]);

    static const double water[3] = {0.16, 0.32, 0.62};
    for (int j = 0; j < LAND_CELLS; j++)
        for (int i = 0; i < LAND_CELLS; i++) {
            uint32_t a = (uint32_t)(j * LAND_N + i), bb = a + 1, c = a + LAND_N + 1, d = a + LAND_N;
            /* alternate the diagonal in a checkerboard so no direction is favoured */
            uint32_t t[2][3] = {{a, bb, c}, {a, c, d}};
            if ((i + j) & 1) {
                uint32_t u[2][3] = {{a, bb, d}, {bb, c, d}};
                memcpy(t, u, sizeof t);
            }
            for (int k = 0; k < 2; k++) {
                double z0 = h[t[k][0]], z1 = h[t[k][1]], z2 = h[t[k][2]], rgb[3];
                if (z0 == sea && z1 == sea && z2 == sea) {
                    memcpy(rgb, water, sizeof rgb);
                } else {
                    land_color(((z0 + z1 + z2) / 3 - sea) / (p->relief - sea), rgb);
                }
                add_tri(&b, t[k][0], t[k][1], t[k][2], rgb);
            }
        }
    assert(b.nv == m->nverts && b.nt == m->ntris);
    /* from the south, above at about 35 degrees, like a fly-over frame */
    set_camera(cam, 0, -200, 185, 0, -4, p->relief * 0.3, 50);
done:
    free(h);
    return rc;
}

static int build_landscape_a(struct mesh *m, struct scene_camera *cam, char *err, size_t errlen)
{
    const struct land_params p = {0x4C414E4453434141ull, 0.52, 22.0, 0.28};
    return build_landscape(&p, m, cam, err, errlen);
}

static int build_landscape_b(struct mesh *m, struct scene_camera *cam, char *err, size_t errlen)
{
    const struct land_params p = {0x4C414E4453434142ull, 0.64, 34.0, 0.18};
    return build_landscape(&p, m, cam, err, errlen);
}

/* ---- rain storm ------------------------------------------------------------ */

#define RAIN_DROPS 3600   /* x 8 triangles = 28,800 */
#define RAIN_GROUND 32    /* 32 x 32 cells x 2 = 2,048;  total 30,848 */
#define RAIN_HALF 50.0    /* ground and drop volume span -50..50 in x and y */

/* Raindrops (octahedra, pointed above) uniformly at random over a grey ground grid. */
static int build_rainstorm(struct mesh *m, struct scene_camera *cam, char *err, size_t errlen)
{
    struct builder b;
    const int gn = RAIN_GROUND + 1;
    int rc = alloc_mesh(m, &b, (uint32_t)(gn * gn + 6 * RAIN_DROPS),
                        (uint32_t)(2 * RAIN_GROUND * RAIN_GROUND + 8 * RAIN_DROPS), err, errlen);
    if (rc != SCENE_BUILD_OK) return rc;

    static const double ground[3] = {0.46, 0.46, 0.48};
    const double cell = 2 * RAIN_HALF / RAIN_GROUND;
    for (int j = 0; j < gn; j++)
        for (int i = 0; i < gn; i++) add_vert(&b, -RAIN_HALF + i * cell, -RAIN_HALF + j * cell, 0);
    for (int j = 0; j < RAIN_GROUND; j++)
        for (int i = 0; i < RAIN_GROUND; i++) {
            uint32_t a = (uint32_t)(j * gn + i);
            add_quad(&b, a, a + 1, a + gn + 1, a + gn, ground);
        }

    struct rng r = {0x5241494E53544F52ull};
    for (int d = 0; d < RAIN_DROPS; d++) {
        double x = rng_range(&r, -RAIN_HALF + 2, RAIN_HALF - 2);
        double y = rng_range(&r, -RAIN_HALF + 2, RAIN_HALF - 2);
        double z = rng_range(&r, 4, 64);
        double rad = rng_range(&r, 0.2, 0.32); /* drops ~0.5 wide, ~5 apart */
        double tint = rng_unit(&r);
        const double rgb[3] = {0.50 + 0.12 * tint, 0.66 + 0.10 * tint, 0.95};
        uint32_t top = add_vert(&b, x, y, z + 3.0 * rad);
        uint32_t bot = add_vert(&b, x, y, z - 1.2 * rad);
        uint32_t e[4] = {add_vert(&b, x + rad, y, z), add_vert(&b, x, y + rad, z), add_vert(&b, x - rad, y, z),
                         add_vert(&b, x, y - rad, z)};
        for (int k = 0; k < 4; k++) {
            add_tri(&b, e[k], e[(k + 1) % 4], top, rgb);
            add_tri(&b, e[(k + 1) % 4], e[k], bot, rgb);
        }
    }
    assert(b.nv == m->nverts && b.nt == m->ntris);
    /* from the side, a little above the ground, looking into the storm */
    set_camera(cam, 0, -190, 40, 0, 0, 30, 45);
    return SCENE_BUILD_OK;
}

/* ---- shaded sphere --------------------------------------------------------- */

#define SPH_DIV 16 /* octahedron subdivided 4 times: 16 segments per edge, 8 x 256 = 2,048 */
#define SPH_R 10.0

/* Octahedron faces on the lattice |a|+|b|+|c| = SPH_DIV, each point pushed out to the sphere. */
static int build_sphere(struct mesh *m, struct scene_camera *cam, char *err, size_t errlen)
{
    enum { W = 2 * SPH_DIV + 1 };
    struct builder b;
    int32_t *index = malloc((size_t)W * W * W * sizeof *index);
    if (!index) {
        snprintf(err, errlen, "out of memory for the sphere's vertex table");
        return SCENE_BUILD_E_NOMEM;
    }
    /* V = 4 n^2 + 2 lattice points, F = 8 n^2 */
    int rc = alloc_mesh(m, &b, 4 * SPH_DIV * SPH_DIV + 2, 8 * SPH_DIV * SPH_DIV, err, errlen);
    if (rc != SCENE_BUILD_OK) goto done;
    for (int k = 0; k < W * W * W; k++) index[k] = -1;

    static const double rgb[3] = {0.85, 0.24, 0.18};
    for (int oct = 0; oct < 8; oct++) {
        int sx = (oct & 1) ? -1 : 1, sy = (oct & 2) ? -1 : 1, sz = (oct & 4) ? -1 : 1;
        int flip = sx * sy * sz < 0; /* corners (x, y, z) are clockwise from outside here */
        uint32_t p[SPH_DIV + 1][SPH_DIV + 1];
        for (int i = 0; i <= SPH_DIV; i++)
            for (int j = 0; i + j <= SPH_DIV; j++) {
                int la = sx * (SPH_DIV - i - j), lb = sy * i, lc = sz * j;
                int32_t *slot = &index[((la + SPH_DIV) * W + lb + SPH_DIV) * W + lc + SPH_DIV];
                if (*slot < 0) {
                    double len = sqrt((double)(la * la + lb * lb + lc * lc));
                    *slot = (int32_t)add_vert(&b, SPH_R * la / len, SPH_R * lb / len, SPH_R * lc / len);
                }
                p[i][j] = (uint32_t)*slot;
            }
        for (int i = 0; i < SPH_DIV; i++)
            for (int j = 0; i + j < SPH_DIV; j++) {
                uint32_t t[2][3] = {{p[i][j], p[i + 1][j], p[i][j + 1]}, {p[i + 1][j], p[i + 1][j + 1], p[i][j + 1]}};
                for (int k = 0; k < (i + j < SPH_DIV - 1 ? 2 : 1); k++) {
                    if (flip)
                        add_tri(&b, t[k][0], t[k][2], t[k][1], rgb);
                    else
                        add_tri(&b, t[k][0], t[k][1], t[k][2], rgb);
                }
            }
    }
    assert(b.nv == m->nverts && b.nt == m->ntris);
    /* centred, from the front and a little above */
    set_camera(cam, 0, -32, 10, 0, 0, 0, 45);
done:
    free(index);
    return rc;
}

/* ---- TM3a board model -------------------------------------------------------- */

#define TM3_BOXES 90
#define TM3_CYLS 8 /* 90 x 12 + 8 x 28 = 1,304 */

/* The TM3a board in millimetres: PCB at z <= 0, parts on top, x along the long side. */
static int build_tm3_model(struct mesh *m, struct scene_camera *cam, char *err, size_t errlen)
{
    struct builder b;
    int rc = alloc_mesh(m, &b, 8 * TM3_BOXES + 2 * CYL_SIDES * TM3_CYLS, 12 * TM3_BOXES + CYL_TRIS * TM3_CYLS,
                        err, errlen);
    if (rc != SCENE_BUILD_OK) return rc;

    static const double pcb[3] = {0.06, 0.38, 0.16}, pcb_edge[3] = {0.55, 0.50, 0.30};
    static const double black[3] = {0.05, 0.05, 0.06}, lid[3] = {0.18, 0.18, 0.20};
    static const double metal[3] = {0.76, 0.76, 0.78}, gold[3] = {0.85, 0.68, 0.25};
    static const double plastic[3] = {0.10, 0.10, 0.11}, beige[3] = {0.80, 0.76, 0.64};
    static const double cap[3] = {0.62, 0.46, 0.30}, elec[3] = {0.10, 0.16, 0.45};
    static const double led_r[3] = {0.90, 0.10, 0.08}, led_g[3] = {0.10, 0.85, 0.20};

    /* 1 box: the PCB, 250 x 200 x 1.6 */
    const double plo[3] = {-125, -100, -1.6}, phi[3] = {125, 100, 0};
    add_box(&b, plo, phi, pcb_edge, pcb);

    /* 4 x 2 boxes: the Virtex 2000E packages (40 mm BGA substrate and lid), 2 x 2 */
    /* 4 x 3 boxes: one SRAM chip (TSOP body and two lead rows) beside each FPGA */
    /* 4 x 12 boxes: decoupling capacitors, three per side around each FPGA */
    for (int f = 0; f < 4; f++) {
        double fx = (f & 1) ? 55 : -55, fy = (f & 2) ? 45 : -45;
        add_box_c(&b, fx, fy, 40, 40, 0, 1.6, black, black);
        add_box_c(&b, fx, fy, 30, 30, 1.6, 2.6, lid, lid);
        double sx = fx + (fx > 0 ? 40 : -40);
        add_box_c(&b, sx, fy, 10, 18, 0, 1.2, black, black);
        add_box_c(&b, sx - 5.6, fy, 1.2, 16, 0, 0.3, metal, metal);
        add_box_c(&b, sx + 5.6, fy, 1.2, 16, 0, 0.3, metal, metal);
        for (int k = -1; k <= 1; k++) {
            add_box_c(&b, fx + 12 * k, fy - 23, 2.0, 1.2, 0, 0.8, cap, cap);
            add_box_c(&b, fx + 12 * k, fy + 23, 2.0, 1.2, 0, 0.8, cap, cap);
            add_box_c(&b, fx - 23, fy + 12 * k, 1.2, 2.0, 0, 0.8, cap, cap);
            add_box_c(&b, fx + 23, fy + 12 * k, 1.2, 2.0, 0, 0.8, cap, cap);
        }
    }
    /* 5 boxes: the host-interface / configuration chip (QFP body, four lead rows) */
    add_box_c(&b, 0, 0, 20, 20, 0, 2.0, black, black);
    add_box_c(&b, 0, -10.9, 17, 1.8, 0, 0.3, metal, metal);
    add_box_c(&b, 0, 10.9, 17, 1.8, 0, 0.3, metal, metal);
    add_box_c(&b, -10.9, 0, 1.8, 17, 0, 0.3, metal, metal);
    add_box_c(&b, 10.9, 0, 1.8, 17, 0, 0.3, metal, metal);
    /* 2 boxes: the host (PCI cable) connector: housing and contact strip */
    add_box_c(&b, 0, -93, 90, 9, 0, 9, beige, beige);
    add_box_c(&b, 0, -93, 80, 3, 9, 9.6, gold, gold);
    /* 4 boxes: expansion headers along the far edge */
    for (int k = 0; k < 4; k++) add_box_c(&b, -93.75 + 62.5 * k, 90, 50, 5, 0, 9, plastic, plastic);
    /* 1 box: the crystal oscillator */
    add_box_c(&b, 0, 30, 14, 9, 0, 5, metal, metal);
    /* 2 x 2 boxes: voltage regulators (TO-220 body and tab) */
    for (int k = 0; k < 2; k++) {
        double y = k ? 12 : -10;
        add_box_c(&b, -113, y, 9, 10, 0, 4.5, black, black);
        add_box_c(&b, -120.5, y, 6, 10, 0, 1.3, metal, metal);
    }
    /* 1 box: the power jack */
    add_box_c(&b, -117, -40, 14, 9, 0, 11, plastic, plastic);
    /* 4 boxes: status LEDs */
    for (int k = 0; k < 4; k++) add_box_c(&b, 112, -30 + 8 * k, 3, 1.6, 0, 1.2, k & 1 ? led_g : led_r, k & 1 ? led_g : led_r);
    /* 8 octagonal cylinders: electrolytic capacitors */
    static const double cxy[TM3_CYLS][2] = {{-110, -80}, {-95, -80}, {95, -80}, {110, -80},
                                            {-113, 62},  {113, 62},  {-113, 75}, {113, 75}};
    for (int k = 0; k < TM3_CYLS; k++) add_cylinder(&b, cxy[k][0], cxy[k][1], 4, 0, 8, elec, metal);

    assert(b.nv == m->nverts && b.nt == m->ntris);
    /* from the front edge, above at about 45 degrees */
    set_camera(cam, 0, -300, 300, 0, -6, 0, 45);
    return SCENE_BUILD_OK;
}

/* ---- the table and the API ----------------------------------------------------- */

struct scene_def {
    const char *name;
    const char *desc;
    uint32_t ntris;
    int (*build)(struct mesh *m, struct scene_camera *cam, char *err, size_t errlen);
};

static const struct scene_def scene_table[] = {
    {"landscape-a", "fractal landscape, diamond-square on 161x161 heights, gentle (roughness 0.52)", 51200,
     build_landscape_a},
    {"landscape-b", "second fractal landscape, other seed, rougher (roughness 0.64), higher relief", 51200,
     build_landscape_b},
    {"rainstorm", "3,600 raindrop octahedra at random over a 32x32 ground grid (loose hierarchy)", 30848,
     build_rainstorm},
    {"sphere", "shaded sphere: octahedron subdivided 4 times, projected to the sphere", 2048, build_sphere},
    {"tm3-model", "the TM3a board: PCB, 4 FPGAs, 4 SRAMs, connectors, capacitors (90 boxes, 8 cylinders)", 1304,
     build_tm3_model},
};

#define NSCENES (sizeof scene_table / sizeof scene_table[0])

size_t scene_count(void) { return NSCENES; }
const char *scene_name(size_t i) { return i < NSCENES ? scene_table[i].name : NULL; }
const char *scene_description(size_t i) { return i < NSCENES ? scene_table[i].desc : NULL; }
uint32_t scene_triangle_count(size_t i) { return i < NSCENES ? scene_table[i].ntris : 0; }

const char *scene_build_status_name(int s)
{
    static const char *const names[] = {"ok", "bad argument", "unknown scene", "out of memory", "write error"};
    return (s >= 0 && (size_t)s < sizeof names / sizeof names[0]) ? names[s] : "unknown";
}

int scene_build(const char *name, struct mesh *out, struct scene_camera *cam, char *err, size_t errlen)
{
    if (!out) {
        snprintf(err, errlen, "scene_build: no output mesh");
        return SCENE_BUILD_E_ARG;
    }
    memset(out, 0, sizeof *out);
    if (!name) {
        snprintf(err, errlen, "scene_build: no scene name");
        return SCENE_BUILD_E_ARG;
    }
    for (size_t i = 0; i < NSCENES; i++) {
        if (strcmp(name, scene_table[i].name) != 0) continue;
        int rc = scene_table[i].build(out, cam, err, errlen);
        if (rc != SCENE_BUILD_OK) mesh_free(out);
        return rc;
    }
    int n = snprintf(err, errlen, "unknown scene \"%s\"; known scenes:", name);
    for (size_t i = 0; i < NSCENES && n >= 0 && (size_t)n < errlen; i++)
        n += snprintf(err + n, errlen - (size_t)n, "%s %s", i ? "," : "", scene_table[i].name);
    return SCENE_BUILD_E_UNKNOWN;
}

int scene_write_obj(const struct mesh *m, const char *path, char *err, size_t errlen)
{
    if (!m || !path || (m->nverts && !m->verts) || (m->ntris && !m->tris)) {
        snprintf(err, errlen, "scene_write_obj: no mesh or no path");
        return SCENE_BUILD_E_ARG;
    }
    FILE *f = fopen(path, "w");
    if (!f) {
        snprintf(err, errlen, "%s: cannot create: %s", path, strerror(errno));
        return SCENE_BUILD_E_IO;
    }
    fprintf(f, "# tm3rt scene: %u vertices, %u triangles\n", m->nverts, m->ntris);
    /* %.9g prints every float exactly enough to read back the same bits */
    for (uint32_t i = 0; i < m->nverts; i++)
        fprintf(f, "v %.9g %.9g %.9g\n", m->verts[i][0], m->verts[i][1], m->verts[i][2]);
    for (uint32_t t = 0; t < m->ntris; t++)
        fprintf(f, "f %u %u %u\n", m->tris[t][0] + 1, m->tris[t][1] + 1, m->tris[t][2] + 1);
    int bad = ferror(f);
    if (fclose(f) != 0 || bad) {
        snprintf(err, errlen, "%s: write failed: %s", path, strerror(errno ? errno : EIO));
        return SCENE_BUILD_E_IO;
    }
    return SCENE_BUILD_OK;
}
