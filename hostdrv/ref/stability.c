/*
 * stability.c - the stability suite (stability.h, issue 14).  Each case builds a
 * float mesh and its rays in scene units, with for each ray whether it must hit
 * (its target lies inside a continuous surface, or it starts inside a closed one);
 * the mesh is compiled twice (per-triangle rounding, and crack-free: the default), every ray is put in the
 * board's format (scene_ray_to_fixed), and every method traces it by brute force
 * against the decoded triangles.  Depth errors are against Moller-Trumbore in
 * double on the float mesh's own vertices (unquantised).  The watertight double
 * test follows Woop, Benthin and Wald, "Watertight Ray/Triangle Intersection"
 * (JCGT 2013), as pbrt-v4 writes it: a shear into ray space, three edge functions
 * whose shared edges are computed from the same operands (so neighbours agree on
 * their sign), a long double recomputation of an edge function that comes out 0.
 * Two-sided, edges inclusive, t > 0, as the paper's datapath.
 * The fixed-point watertight method is the chip's (isect_wt_test, `--method
 * watertight`), on the same prepared records and rays as the paper's.
 */
#include "stability.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "isect.h"
#include "isect_wt.h"
#include "mesh.h"
#include "scene_compile.h"

/* ---- case builder ------------------------------------------------------------------ */

struct gen {
    struct mesh m;
    uint32_t vcap, tcap, nv, nt;
    double (*ro)[3], (*rd)[3];
    uint8_t *rexp;
    uint32_t rcap, nr;
    int flat;       /* expected from the board's ray against the plane z = 0 inside box */
    int exact;      /* 1: add rays through exact points of interior edges, 2: of interior vertices */
    double box[4];  /* x0, x1, y0, y1 (scene units) */
    uint64_t rng;
};

static double rnd(struct gen *g) /* uniform [0, 1), splitmix64 */
{
    uint64_t z = (g->rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return (double)((z ^ (z >> 31)) >> 11) / 9007199254740992.0;
}

static int gen_init(struct gen *g, uint32_t vcap, uint32_t tcap, uint32_t rcap, uint64_t seed)
{
    memset(g, 0, sizeof *g);
    char err[160];
    if (mesh_alloc(&g->m, vcap, tcap, 0, err, sizeof err) != MESH_OK) return -1;
    g->vcap = vcap;
    g->tcap = tcap;
    g->rcap = rcap;
    g->ro = malloc(rcap * sizeof *g->ro);
    g->rd = malloc(rcap * sizeof *g->rd);
    g->rexp = malloc(rcap);
    g->rng = seed;
    return g->ro && g->rd && g->rexp ? 0 : -1;
}

static void gen_free(struct gen *g)
{
    mesh_free(&g->m);
    free(g->ro);
    free(g->rd);
    free(g->rexp);
}

static uint32_t vert(struct gen *g, double x, double y, double z)
{
    if (g->nv == g->vcap) return 0; /* capacities are sized per case; never reached */
    g->m.verts[g->nv][0] = (float)x;
    g->m.verts[g->nv][1] = (float)y;
    g->m.verts[g->nv][2] = (float)z;
    return g->nv++;
}

static void tri(struct gen *g, uint32_t a, uint32_t b, uint32_t c)
{
    if (g->nt == g->tcap) return;
    g->m.tris[g->nt][0] = a;
    g->m.tris[g->nt][1] = b;
    g->m.tris[g->nt][2] = c;
    g->nt++;
}

/* A ray from o towards target p (scene units); expect: it must hit. */
static void ray_to(struct gen *g, const double o[3], const double p[3], int expect)
{
    if (g->nr == g->rcap) return;
    for (int k = 0; k < 3; k++) {
        g->ro[g->nr][k] = o[k];
        g->rd[g->nr][k] = p[k] - o[k];
    }
    g->rexp[g->nr++] = (uint8_t)expect;
}

static void vpos(const struct gen *g, uint32_t v, double p[3])
{
    for (int k = 0; k < 3; k++) p[k] = g->m.verts[v][k];
}

/* A point of the segment a-b (vertex ids) at s, or of triangle abc at (s, r). */
static void lerp3(const struct gen *g, uint32_t a, uint32_t b, uint32_t c, double s, double r, double p[3])
{
    double A[3], B[3], C[3];
    vpos(g, a, A);
    vpos(g, b, B);
    vpos(g, c, C);
    for (int k = 0; k < 3; k++) p[k] = A[k] + s * (B[k] - A[k]) + r * (C[k] - A[k]);
}

/* An n x n grid over [0, 1]^2 * size + at, z = 0 plane before jitter: interior
 * vertices jittered by up to jxy of a cell in x, y and jz in z.  Returns the first
 * vertex; vertex (i, j) is first + j (n + 1) + i; cell (i, j) has triangles
 * (i,j)(i+1,j)(i+1,j+1) and (i,j)(i+1,j+1)(i,j+1). */
static uint32_t grid(struct gen *g, int n, double jxy, double jz, double size, const double at[3])
{
    uint32_t first = g->nv;
    for (int j = 0; j <= n; j++)
        for (int i = 0; i <= n; i++) {
            int in = i > 0 && i < n && j > 0 && j < n;
            double x = (i + (in ? (2 * rnd(g) - 1) * jxy : 0)) / n, y = (j + (in ? (2 * rnd(g) - 1) * jxy : 0)) / n;
            double z = in ? (2 * rnd(g) - 1) * jz / n : 0;
            vert(g, at[0] + x * size, at[1] + y * size, at[2] + z * size);
        }
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            uint32_t a = first + (uint32_t)(j * (n + 1) + i), b = a + 1, c = a + (uint32_t)n + 2, d = a + (uint32_t)n + 1;
            tri(g, a, b, c);
            tri(g, a, c, d);
        }
    return first;
}

/* Rays from eye at points along every interior edge of the grid (5 per edge), and
 * at `random` points inside triangles of interior cells. */
static void grid_rays(struct gen *g, uint32_t first, int n, const double eye[3], int random)
{
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            uint32_t a = first + (uint32_t)(j * (n + 1) + i), b = a + 1, c = a + (uint32_t)n + 2, d = a + (uint32_t)n + 1;
            for (int s = 1; s <= 9; s += 2) {
                double p[3];
                lerp3(g, a, c, c, s / 10.0, 0, p); /* the diagonal */
                ray_to(g, eye, p, 1);
                if (j > 0) { lerp3(g, a, b, b, s / 10.0, 0, p); ray_to(g, eye, p, 1); }
                if (i > 0) { lerp3(g, a, d, d, s / 10.0, 0, p); ray_to(g, eye, p, 1); }
            }
        }
    for (int k = 0; k < random; k++) {
        int i = 1 + (int)(rnd(g) * (n - 2)), j = 1 + (int)(rnd(g) * (n - 2));
        uint32_t a = first + (uint32_t)(j * (n + 1) + i), c = a + (uint32_t)n + 2;
        uint32_t o = rnd(g) < 0.5 ? a + 1 : a + (uint32_t)n + 1;
        double s = rnd(g), r = rnd(g), p[3];
        if (s + r > 1) { s = 1 - s; r = 1 - r; }
        lerp3(g, a, c, o, s, r, p);
        ray_to(g, eye, p, 1);
    }
}

/* A unit direction, uniform on the sphere. */
static void rnd_dir(struct gen *g, double d[3])
{
    double z = 2 * rnd(g) - 1, a = 2 * M_PI * rnd(g), r = sqrt(1 - z * z);
    d[0] = r * cos(a);
    d[1] = r * sin(a);
    d[2] = z;
}

/* A closed UV sphere of radius 1 (+- bump) at the origin: rings x segs, pole fans. */
static void bumpy_sphere(struct gen *g, int rings, int segs, double bump)
{
    uint32_t top = vert(g, 0, 0, 1), first = g->nv;
    for (int r = 1; r < rings; r++)
        for (int s = 0; s < segs; s++) {
            double th = M_PI * r / rings, ph = 2 * M_PI * s / segs, rad = 1 + bump * (2 * rnd(g) - 1);
            vert(g, rad * sin(th) * cos(ph), rad * sin(th) * sin(ph), rad * cos(th));
        }
    uint32_t bot = vert(g, 0, 0, -1);
    for (int s = 0; s < segs; s++) {
        uint32_t s1 = (uint32_t)((s + 1) % segs);
        tri(g, top, first + (uint32_t)s, first + s1);
        for (int r = 0; r + 2 < rings; r++) {
            uint32_t a = first + (uint32_t)(r * segs + s), b = first + (uint32_t)(r * segs) + s1;
            tri(g, a, a + (uint32_t)segs, b + (uint32_t)segs);
            tri(g, a, b + (uint32_t)segs, b);
        }
        uint32_t last = first + (uint32_t)((rings - 2) * segs);
        tri(g, bot, last + s1, last + (uint32_t)s);
    }
}

/* A closed cube [-1, 1]^3, n x n quads per face, vertices shared along its edges. */
static void cube(struct gen *g, int n)
{
    uint32_t base = g->nv;
    int side = n + 1;
    /* every lattice point on the surface, indexed through a side^3 table */
    uint32_t *idx = malloc((size_t)side * side * side * sizeof *idx);
    if (!idx) return;
    for (int x = 0; x < side; x++)
        for (int y = 0; y < side; y++)
            for (int z = 0; z < side; z++) {
                int on = x == 0 || y == 0 || z == 0 || x == n || y == n || z == n;
                idx[(x * side + y) * side + z] = on ? vert(g, 2.0 * x / n - 1, 2.0 * y / n - 1, 2.0 * z / n - 1) : 0;
            }
    (void)base;
    for (int f = 0; f < 6; f++) {
        int ax = f / 2, hi = f % 2, u = (ax + 1) % 3, v = (ax + 2) % 3;
        for (int a = 0; a < n; a++)
            for (int b = 0; b < n; b++) {
                uint32_t q[4];
                int cs[4][2] = {{a, b}, {a + 1, b}, {a + 1, b + 1}, {a, b + 1}};
                for (int k = 0; k < 4; k++) {
                    int c[3];
                    c[ax] = hi ? n : 0;
                    c[u] = cs[k][0];
                    c[v] = cs[k][1];
                    q[k] = idx[(c[0] * side + c[1]) * side + c[2]];
                }
                tri(g, q[0], q[1], q[2]);
                tri(g, q[0], q[2], q[3]);
            }
    }
    free(idx);
}

/* ---- the cases ----------------------------------------------------------------------- */

enum case_id {
    C_GRID_EDGES, C_GRID_VERTS, C_FAN, C_ZERO_AREA, C_TJUNCTION, C_JITTER, C_SPHERE_IN, C_SPHERE_OUT, C_CUBE_IN,
    C_CUBE_OUT, C_GRAZING, C_PARALLEL, C_FAR, C_TINY, C_HUGE, C_COUNT
};

static const struct {
    const char *name, *what;
    int continuous;
} case_info[C_COUNT] = {
    {"grid-edges", "8x8 grid, rays at 5 points of every interior edge from two eyes, and exactly through 15 "
                   "lattice points of each interior edge", 1},
    {"grid-vertices", "8x8 grid, rays at every interior vertex from 8 eyes, and exactly through every interior vertex "
                      "from random directions", 1},
    {"fan-slivers", "fan of 1,000 slivers seen head-on, rays on the spokes and inside", 1},
    {"zero-area", "6x6 grid with a collinear and a collapsed triangle in every cell", 1},
    {"t-junction", "grid halves of 4 and 8 rows meeting in T-junctions (a mesh defect)", 0},
    {"jittered-x4096", "8x8 grid, vertices jittered, scaled x4096: vertices round apart", 1},
    {"sphere-inside", "bumpy closed sphere (12x24), rays from inside", 1},
    {"sphere-outside", "bumpy closed sphere, rays from outside through its interior", 1},
    {"cube-inside", "closed cube, 2x2 quads per face, rays from inside", 1},
    {"cube-outside", "closed cube, rays from outside through its interior", 1},
    {"grazing", "8x8 grid, rays 0.1 to 0.001 rad from the surface", 1},
    {"near-parallel", "8x8 grid, rays 3e-4 to 6.7e-6 rad from the surface", 1},
    {"far-from-origin", "jittered 8x8 grid 100 extents from the origin", 1},
    {"tiny-extent", "jittered 8x8 grid of extent 1e-6", 1},
    {"huge-extent", "jittered 8x8 grid of extent 1e6", 1},
};

/* Build case c into g; 0, or -1 out of memory. */
static int build_case(int c, struct gen *g)
{
    static const double zero[3] = {0, 0, 0};
    if (gen_init(g, 2048, 2048, 4096, 0x5eed0000u + (uint64_t)c) != 0) return -1;
    switch (c) {
    case C_GRID_EDGES: {
        uint32_t f = grid(g, 8, 0, 0, 1, zero);
        double e1[3] = {0.37, 0.41, 1.5}, e2[3] = {-0.8, 0.2, 0.9};
        grid_rays(g, f, 8, e1, 0);
        grid_rays(g, f, 8, e2, 0);
        g->exact = 1;
        g->box[0] = g->box[2] = 0.01;
        g->box[1] = g->box[3] = 0.99;
        break;
    }
    case C_GRID_VERTS: {
        uint32_t f = grid(g, 8, 0, 0, 1, zero);
        for (int e = 0; e < 8; e++) {
            double a = 2 * M_PI * e / 8, eye[3] = {0.5 + cos(a), 0.5 + sin(a), 0.3 + 0.2 * e};
            for (uint32_t v = 0; v < 81; v++) {
                int i = (int)(v % 9), j = (int)(v / 9);
                double p[3];
                if (i == 0 || j == 0 || i == 8 || j == 8) continue;
                vpos(g, f + v, p);
                ray_to(g, eye, p, 1);
            }
        }
        g->exact = 2;
        g->box[0] = g->box[2] = 0.01;
        g->box[1] = g->box[3] = 0.99;
        break;
    }
    case C_FAN: {
        uint32_t ctr = vert(g, 0, 0, 0), ring = g->nv;
        const int n = 1000;
        for (int k = 0; k < n; k++) vert(g, cos(2 * M_PI * k / n), sin(2 * M_PI * k / n), 0);
        for (int k = 0; k < n; k++) tri(g, ctr, ring + (uint32_t)k, ring + (uint32_t)((k + 1) % n));
        double eye[3] = {0.01, 0.02, 2}, p[3] = {0, 0, 0};
        ray_to(g, eye, p, 1);
        for (int k = 0; k < n; k += 5)
            for (int s = 1; s <= 9; s += 2) {
                lerp3(g, ctr, ring + (uint32_t)k, ctr, s / 10.0, 0, p);
                ray_to(g, eye, p, 1);
            }
        for (int k = 0; k < 1000; k++) {
            double r = 0.9 * sqrt(rnd(g)), a = 2 * M_PI * rnd(g), q[3] = {r * cos(a), r * sin(a), 0};
            ray_to(g, eye, q, 1);
        }
        break;
    }
    case C_ZERO_AREA: {
        uint32_t f = grid(g, 6, 0, 0, 1, zero);
        for (int j = 0; j < 6; j++)
            for (int i = 0; i < 6; i++) {
                uint32_t a = f + (uint32_t)(j * 7 + i), b = a + 1, m = vert(g, (i + 0.5) / 6, j / 6.0, 0);
                tri(g, a, m, b); /* collinear, on the cell's lower edge */
                tri(g, a, a, b + 7); /* collapsed onto the diagonal */
            }
        double eye[3] = {0.3, 0.6, 1.2};
        grid_rays(g, f, 6, eye, 500);
        break;
    }
    case C_TJUNCTION: {
        /* left half: 4 x 4 cells over x in [0, 0.5]; right half: 4 x 8 over [0.5, 1] */
        uint32_t L = g->nv;
        for (int j = 0; j <= 4; j++)
            for (int i = 0; i <= 4; i++) vert(g, i / 8.0, j / 4.0, 0);
        uint32_t R = g->nv;
        for (int j = 0; j <= 8; j++)
            for (int i = 0; i <= 4; i++) vert(g, 0.5 + i / 8.0, j / 8.0, 0);
        for (int j = 0; j < 4; j++)
            for (int i = 0; i < 4; i++) {
                uint32_t a = L + (uint32_t)(j * 5 + i);
                tri(g, a, a + 1, a + 6);
                tri(g, a, a + 6, a + 5);
            }
        for (int j = 0; j < 8; j++)
            for (int i = 0; i < 4; i++) {
                uint32_t a = R + (uint32_t)(j * 5 + i);
                tri(g, a, a + 1, a + 6);
                tri(g, a, a + 6, a + 5);
            }
        double eye[3] = {0.45, 0.5, 1.0};
        for (int k = 1; k < 400; k++) {
            double p[3] = {0.5, k / 400.0, 0};
            ray_to(g, eye, p, 1);
        }
        for (int k = 0; k < 600; k++) {
            double p[3] = {0.1 + 0.8 * rnd(g), 0.1 + 0.8 * rnd(g), 0};
            ray_to(g, eye, p, 1);
        }
        break;
    }
    case C_JITTER: case C_FAR: case C_TINY: case C_HUGE: {
        double size = c == C_JITTER ? 4096 : c == C_TINY ? 1e-6 : c == C_HUGE ? 1e6 : 1;
        double at[3] = {0, 0, 0};
        if (c == C_FAR) at[0] = 100, at[1] = -70, at[2] = 40;
        uint32_t f = grid(g, 8, 0.3, 0.2, size, at);
        double eye[3] = {at[0] + 0.43 * size, at[1] + 0.52 * size, at[2] + 1.4 * size};
        grid_rays(g, f, 8, eye, 800);
        break;
    }
    case C_SPHERE_IN: case C_SPHERE_OUT:
        bumpy_sphere(g, 12, 24, 0.05);
        for (int k = 0; k < 3000; k++) {
            double d[3], o[3] = {0.03, -0.02, 0.05}, p[3];
            rnd_dir(g, d);
            if (c == C_SPHERE_OUT) {
                for (int i = 0; i < 3; i++) o[i] = 3 * d[i];
                rnd_dir(g, d);
                double r = 0.8 * cbrt(rnd(g));
                for (int i = 0; i < 3; i++) p[i] = r * d[i];
            } else {
                for (int i = 0; i < 3; i++) p[i] = o[i] + d[i];
            }
            ray_to(g, o, p, 1);
        }
        break;
    case C_CUBE_IN: case C_CUBE_OUT:
        cube(g, 2);
        for (int k = 0; k < 3000; k++) {
            double d[3], o[3] = {0.1, 0.05, -0.07}, p[3];
            rnd_dir(g, d);
            if (c == C_CUBE_OUT) {
                for (int i = 0; i < 3; i++) o[i] = 3 * d[i], p[i] = 0.9 * (2 * rnd(g) - 1);
            } else {
                for (int i = 0; i < 3; i++) p[i] = o[i] + d[i];
            }
            ray_to(g, o, p, 1);
        }
        /* and at the cube's own edges and corners from outside */
        if (c == C_CUBE_OUT)
            for (int k = 0; k < 500; k++) {
                double o[3], d[3], p[3] = {1, 1, 2 * rnd(g) - 1};
                rnd_dir(g, d);
                for (int i = 0; i < 3; i++) o[i] = 4 * d[i];
                ray_to(g, o, p, 0); /* a grazing hit of an edge is no must */
            }
        break;
    case C_GRAZING: case C_PARALLEL: {
        grid(g, 8, 0, 0, 1, zero);
        static const double ang[2][5] = {{1e-1, 3e-2, 1e-2, 3e-3, 1e-3}, {3e-4, 1e-4, 3e-5, 1e-5, 6.7e-6}};
        g->flat = 1;
        g->box[0] = g->box[2] = 0.02;
        g->box[1] = g->box[3] = 0.98;
        for (int k = 0; k < 1500; k++) {
            double a = ang[c == C_PARALLEL][k % 5], az = 2 * M_PI * rnd(g);
            double p[3] = {0.2 + 0.6 * rnd(g), 0.2 + 0.6 * rnd(g), 0}, d[3] = {cos(az) * cos(a), sin(az) * cos(a), -sin(a)};
            double o[3];
            for (int i = 0; i < 3; i++) o[i] = p[i] - 0.5 * d[i];
            ray_to(g, o, p, 1); /* recomputed from the board's ray */
        }
        break;
    }
    default:
        break;
    }
    g->m.nverts = g->nv;
    g->m.ntris = g->nt;
    return 0;
}

/* ---- methods -------------------------------------------------------------------- */

/* Watertight ray-triangle test in double (Woop, Benthin, Wald 2013); t in units of
 * |d|.  Two-sided, inclusive edges, t > 0. */
static int woop_double(const double v[3][3], const double o[3], const double d[3], double *t_out)
{
    int kz = fabs(d[0]) > fabs(d[1]) ? (fabs(d[0]) > fabs(d[2]) ? 0 : 2) : (fabs(d[1]) > fabs(d[2]) ? 1 : 2);
    int kx = (kz + 1) % 3, ky = (kx + 1) % 3;
    if (d[kz] < 0) { int s = kx; kx = ky; ky = s; }
    double sx = -d[kx] / d[kz], sy = -d[ky] / d[kz], sz = 1.0 / d[kz];
    double p[3][3]; /* x, y, z of each vertex in ray space */
    for (int i = 0; i < 3; i++) {
        double a[3] = {v[i][0] - o[0], v[i][1] - o[1], v[i][2] - o[2]};
        p[i][0] = a[kx] + sx * a[kz];
        p[i][1] = a[ky] + sy * a[kz];
        p[i][2] = a[kz];
    }
    double e0 = p[1][0] * p[2][1] - p[1][1] * p[2][0];
    double e1 = p[2][0] * p[0][1] - p[2][1] * p[0][0];
    double e2 = p[0][0] * p[1][1] - p[0][1] * p[1][0];
    if (e0 == 0 || e1 == 0 || e2 == 0) { /* exactly on an edge in double: decide in long double */
        e0 = (double)((long double)p[1][0] * p[2][1] - (long double)p[1][1] * p[2][0]);
        e1 = (double)((long double)p[2][0] * p[0][1] - (long double)p[2][1] * p[0][0]);
        e2 = (double)((long double)p[0][0] * p[1][1] - (long double)p[0][1] * p[1][0]);
    }
    if ((e0 < 0 || e1 < 0 || e2 < 0) && (e0 > 0 || e1 > 0 || e2 > 0)) return 0;
    double det = e0 + e1 + e2;
    if (det == 0) return 0;
    double ts = (e0 * p[0][2] + e1 * p[1][2] + e2 * p[2][2]) * sz;
    if ((det < 0 && ts >= 0) || (det > 0 && ts <= 0)) return 0;
    *t_out = ts / det;
    return 1;
}

/* Nearest hit of one ray over n triangles by one method; *ties: triangles at it. */
struct traced {
    int hit;
    double t;   /* units of |d| */
    uint32_t ties;
};

/* The fixed-point methods as the chip runs them: the paper's (wt NULL) or the
 * watertight one (wt: its prepared records). */
static void trace_fixed(const struct isect_fast *f, const struct isect_fast_tri *ft, const struct isect_wt *wf,
                        const struct isect_wt_tri *wt, uint32_t n, const struct tm3_ray *ray, struct traced *out)
{
    struct isect_ray r;
    struct isect_fast_ray fr;
    struct isect_wt_ray wr;
    isect_ray_from_scene(ray, &r);
    isect_fast_ray_prepare(f, &r, &fr);
    isect_wt_ray_prepare(wf, &r, &wr);
    uint32_t best = UINT32_MAX, ties = 0;
    for (uint32_t k = 0; k < n; k++) {
        struct isect_result res;
        if (wt) isect_wt_test(wf, &wt[k], &wr, &res);
        else isect_fast_test(f, &ft[k], &fr, &res);
        if (!res.hit) continue;
        if (res.t < best) { best = res.t; ties = 1; }
        else if (res.t == best) ties++;
    }
    out->hit = best != UINT32_MAX;
    out->t = out->hit ? best / 65536.0 : INFINITY;
    out->ties = ties;
}

static void trace_double(int watertight, const double (*v)[3][3], uint32_t n, const double o[3], const double d[3],
                         struct traced *out)
{
    double best = INFINITY;
    uint32_t ties = 0;
    for (uint32_t k = 0; k < n; k++) {
        double t;
        if (watertight) {
            if (!woop_double(v[k], o, d, &t)) continue;
        } else {
            struct isect_hit_f64 h;
            isect_ref_double(v[k], o, d, &h);
            if (!h.hit) continue;
            t = h.t;
        }
        if (t < best) { /* a new nearest; the old one ties it when within 1e-12 */
            ties = best - t <= 1e-12 * t ? ties + 1 : 1;
            best = t;
        } else if (t - best <= 1e-12 * best) {
            ties++;
        }
    }
    out->hit = isfinite(best);
    out->t = best;
    out->ties = ties;
}

/* ---- running a case ---------------------------------------------------------------- */

struct compiled {
    struct scene_image img;
    struct isect_fast_tri *ft;
    struct isect_wt_tri *wt;
    double (*v)[3][3];
};

static int compile_for(const struct gen *g, double fill, int watertight, struct isect_fast *f,
                       const struct isect_wt *wf, struct compiled *cp, char *err, size_t errlen)
{
    memset(cp, 0, sizeof *cp);
    struct scene_opts so = scene_opts_default();
    so.fill = fill;
    so.watertight = watertight;
    if (scene_compile(&g->m, &so, &cp->img, err, errlen) != SCENE_OK) return -1;
    uint32_t n = cp->img.stats.triangles;
    cp->ft = malloc((size_t)n * sizeof *cp->ft);
    cp->v = malloc((size_t)n * sizeof *cp->v);
    cp->wt = malloc((size_t)n * sizeof *cp->wt);
    if (!cp->ft || !cp->v || !cp->wt) {
        snprintf(err, errlen, "out of memory");
        return -1;
    }
    struct isect_widths w = isect_widths_default();
    for (uint32_t k = 0; k < n; k++) {
        struct tm3_tri_rec rec;
        struct tm3_tri t;
        struct isect_tri it;
        tm3_words_load(cp->img.sram + tm3_tri_addr(k), rec.w, TM3_TRI_WORDS);
        tm3_tri_unpack(&rec, &t);
        isect_tri_from_scene(&t, k, &it);
        isect_fast_tri_prepare(f, &it, &cp->ft[k]);
        isect_wt_tri_prepare(wf, &it, &cp->wt[k]);
        isect_tri_dequantise(&w, &it, cp->v[k]);
    }
    return 0;
}

static void compiled_free(struct compiled *cp)
{
    scene_image_free(&cp->img);
    free(cp->ft);
    free(cp->wt);
    free(cp->v);
}

/* Must the board's ray hit the flat case's plane z = 0 inside its box? */
static int flat_expected(const struct gen *g, const struct scene_world *w, const struct tm3_ray *r)
{
    if (r->d[2] == 0) return 0;
    double oz = (double)r->o[2] - SCENE_WORLD_CENTER; /* the plane is at the world centre (its z extent is 0) */
    double t = -oz / r->d[2];
    if (!(t > 0)) return 0;
    double x = w->center[0] + ((double)r->o[0] + t * r->d[0] - SCENE_WORLD_CENTER) / w->scale;
    double y = w->center[1] + ((double)r->o[1] + t * r->d[1] - SCENE_WORLD_CENTER) / w->scale;
    return x >= g->box[0] && x <= g->box[1] && y >= g->box[2] && y <= g->box[3];
}

/* Rays that pass exactly through world lattice points of the crack-free compile's
 * decoded triangles (cp), inside the box: on every edge at its sixteenths (the
 * snapped vertices are multiples of 16 apart at scale >= 1, so these are lattice
 * points), or at the vertices (g->exact 2: 8 rays per first corner of a triangle, 1
 * per other corner).  A direction from above,
 * an origin an integer number of directions back: the board's format holds the ray
 * exactly.  Appended to rays; returns the new count. */
static uint32_t exact_rays(struct gen *g, const struct compiled *cp, const struct scene_world *w,
                           struct tm3_ray *rays, uint8_t *expect, uint32_t nr, uint32_t cap)
{
    uint32_t n = cp->img.stats.triangles;
    for (uint32_t t = 0; t < n; t++)
        for (int e = 0; e < 3; e++)
            for (int i = g->exact == 2 ? 0 : 1; i < (g->exact == 2 ? 8 : 16); i++) {
                const double *a = cp->v[t][e], *b = cp->v[t][(e + 1) % 3];
                double p[3];
                for (int k = 0; k < 3; k++) p[k] = g->exact == 2 ? a[k] : a[k] + (b[k] - a[k]) * i / 16;
                if (p[0] != floor(p[0]) || p[1] != floor(p[1]) || p[2] != floor(p[2])) continue;
                double sx = w->center[0] + (p[0] - SCENE_WORLD_CENTER) / w->scale;
                double sy = w->center[1] + (p[1] - SCENE_WORLD_CENTER) / w->scale;
                if (sx < g->box[0] || sx > g->box[1] || sy < g->box[2] || sy > g->box[3] || nr == cap) continue;
                struct tm3_ray *r = &rays[nr];
                memset(r, 0, sizeof *r);
                r->d[0] = (int16_t)(40000 * rnd(g) - 20000);
                r->d[1] = (int16_t)(40000 * rnd(g) - 20000);
                r->d[2] = -TM3_DIR_MAX;
                int ok = 1;
                for (int k = 0; k < 3; k++) {
                    double o = p[k] - 200.0 * r->d[k];
                    ok &= o >= 0 && o <= TM3_WORLD_MAX;
                    r->o[k] = ok ? (uint32_t)o : 0;
                }
                if (!ok) continue;
                r->id = nr;
                expect[nr++] = 1;
                if (g->exact == 2 && e > 0) break; /* each vertex once per triangle corner 0 */
            }
    return nr;
}

static int run_case(int c, struct stab_case *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    out->name = case_info[c].name;
    out->what = case_info[c].what;
    out->continuous = case_info[c].continuous;
    struct gen g;
    struct compiled cp[STAB_COMPILES];
    memset(cp, 0, sizeof cp);
    double (*truth_v)[3][3] = NULL;
    struct tm3_ray *rays = NULL;
    uint8_t *expects = NULL;
    int rc = -1;
    if (build_case(c, &g) != 0) {
        snprintf(err, errlen, "%s: out of memory", out->name);
        goto done;
    }
    out->triangles = g.nt;
    double fill = scene_fill_to_include(&g.m, (const double(*)[3])g.ro, g.nr, 1.0);
    struct isect_widths w = isect_widths_default();
    struct isect_fast f;
    struct isect_wt wf;
    isect_fast_init(&f, &w);
    isect_wt_init(&wf, &w);
    for (int k = 0; k < STAB_COMPILES; k++) {
        if (compile_for(&g, fill, k == STAB_CRACK_FREE, &f, &wf, &cp[k], err, errlen) != 0) goto done;
        out->split_vertices[k] = cp[k].img.stats.split_vertices;
        out->max_quant_error[k] = cp[k].img.stats.max_quant_error;
    }
    const struct scene_world *wd = &cp[0].img.world;
    truth_v = malloc((size_t)g.nt * sizeof *truth_v);
    if (!truth_v) {
        snprintf(err, errlen, "out of memory");
        goto done;
    }
    for (uint32_t t = 0; t < g.nt; t++)
        for (int j = 0; j < 3; j++) {
            double p[3];
            vpos(&g, g.m.tris[t][j], p);
            scene_to_world(wd, p, truth_v[t][j]);
        }
    double err_sum[STAB_COMPILES][STAB_METHODS] = {{0}};
    uint32_t cap = g.nr + (g.exact ? 16 * 3 * g.nt : 0), nr = 0;
    rays = malloc((size_t)cap * sizeof *rays);
    expects = malloc(cap ? cap : 1);
    if (!rays || !expects) {
        snprintf(err, errlen, "out of memory");
        goto done;
    }
    for (uint32_t i = 0; i < g.nr; i++) {
        if (scene_ray_to_fixed(wd, g.ro[i], g.rd[i], i, &rays[nr]) != 0) continue;
        expects[nr] = (uint8_t)(g.flat ? flat_expected(&g, wd, &rays[nr]) : g.rexp[i]);
        nr++;
    }
    if (g.exact) nr = exact_rays(&g, &cp[STAB_CRACK_FREE], wd, rays, expects, nr, cap);
    out->rays = nr;
    for (uint32_t i = 0; i < nr; i++) {
        struct tm3_ray ray = rays[i];
        if (!expects[i]) continue;
        out->expected++;
        double o[3] = {ray.o[0], ray.o[1], ray.o[2]}, d[3] = {ray.d[0], ray.d[1], ray.d[2]};
        struct traced truth;
        trace_double(0, (const double(*)[3][3])truth_v, g.nt, o, d, &truth);
        out->truth_holes += !truth.hit;
        for (int k = 0; k < STAB_COMPILES; k++)
            for (int m = 0; m < STAB_METHODS; m++) {
                struct traced r;
                if (m == STAB_FIXED_MT || m == STAB_FIXED_WT)
                    trace_fixed(&f, cp[k].ft, &wf, m == STAB_FIXED_WT ? cp[k].wt : NULL, g.nt, &ray, &r);
                else trace_double(m == STAB_DOUBLE_WT, (const double(*)[3][3])cp[k].v, g.nt, o, d, &r);
                struct stab_cell *cell = &out->cell[k][m];
                if (!r.hit) {
                    cell->holes++;
                    continue;
                }
                cell->hits++;
                cell->double_hits += r.ties > 1;
                if (truth.hit && truth.t > 0) {
                    double e = fabs(r.t - truth.t) / truth.t;
                    err_sum[k][m] += e;
                    if (e > cell->depth_err_max) cell->depth_err_max = e;
                }
            }
    }
    for (int k = 0; k < STAB_COMPILES; k++)
        for (int m = 0; m < STAB_METHODS; m++)
            out->cell[k][m].depth_err_mean = out->cell[k][m].hits ? err_sum[k][m] / out->cell[k][m].hits : 0;
    rc = 0;
done:
    for (int k = 0; k < STAB_COMPILES; k++) compiled_free(&cp[k]);
    free(truth_v);
    free(rays);
    free(expects);
    gen_free(&g);
    return rc;
}

int stab_run(struct stab_case *out, size_t max, size_t *n, char *err, size_t errlen)
{
    *n = 0;
    for (int c = 0; c < C_COUNT && *n < max; c++) {
        if (run_case(c, &out[*n], err, errlen) != 0) return -1;
        (*n)++;
    }
    return 0;
}

const char *stab_method_name(int m)
{
    static const char *const names[STAB_METHODS] = {"paper MT, fixed point", "watertight, fixed point", "MT, double",
                                                    "watertight, double"};
    return m >= 0 && m < STAB_METHODS ? names[m] : "?";
}

const char *stab_compile_name(int k)
{
    return k == STAB_AS_TODAY ? "per-triangle" : k == STAB_CRACK_FREE ? "crack-free" : "?";
}

void stab_markdown(FILE *f, const struct stab_case *c, size_t n)
{
    fprintf(f, "Cases:\n\n");
    for (size_t i = 0; i < n; i++) fprintf(f, "- `%s`: %s.\n", c[i].name, c[i].what);
    fprintf(f, "\n");
    fprintf(f, "| case | triangles | rays | rays that must hit | split vertices (per-triangle → crack-free) | holes: MT, "
               "double, float mesh |");
    for (int k = 0; k < STAB_COMPILES; k++)
        for (int m = 0; m < STAB_METHODS; m++) fprintf(f, " holes: %s, %s |", stab_method_name(m), stab_compile_name(k));
    fprintf(f, "\n|---|---:|---:|---:|---:|---:|");
    for (int i = 0; i < STAB_COMPILES * STAB_METHODS; i++) fprintf(f, "---:|");
    fprintf(f, "\n");
    for (size_t i = 0; i < n; i++) {
        fprintf(f, "| `%s`%s | %u | %u | %u | %u → %u | %u |", c[i].name, c[i].continuous ? "" : " (not continuous)",
                c[i].triangles, c[i].rays, c[i].expected, c[i].split_vertices[0], c[i].split_vertices[1],
                c[i].truth_holes);
        for (int k = 0; k < STAB_COMPILES; k++)
            for (int m = 0; m < STAB_METHODS; m++) fprintf(f, " %u |", c[i].cell[k][m].holes);
        fprintf(f, "\n");
    }
    fprintf(f, "\n| case | max vertex error, world units (per-triangle → crack-free) |");
    for (int k = 0; k < STAB_COMPILES; k++)
        fprintf(f, " depth error max (mean): paper MT, fixed, %s | double hits: paper MT, fixed, %s |",
                stab_compile_name(k), stab_compile_name(k));
    fprintf(f, " depth error max (mean): watertight, fixed, crack-free | double hits: watertight, fixed, crack-free |"
               " double hits: watertight, double, crack-free |\n|---|---:|");
    for (int k = 0; k < STAB_COMPILES; k++) fprintf(f, "---:|---:|");
    fprintf(f, "---:|---:|---:|\n");
    for (size_t i = 0; i < n; i++) {
        fprintf(f, "| `%s` | %.0f → %.0f |", c[i].name, c[i].max_quant_error[0], c[i].max_quant_error[1]);
        for (int k = 0; k < STAB_COMPILES; k++)
            fprintf(f, " %.2g (%.2g) | %u |", c[i].cell[k][STAB_FIXED_MT].depth_err_max,
                    c[i].cell[k][STAB_FIXED_MT].depth_err_mean, c[i].cell[k][STAB_FIXED_MT].double_hits);
        const struct stab_cell *wt = &c[i].cell[STAB_CRACK_FREE][STAB_FIXED_WT];
        fprintf(f, " %.2g (%.2g) | %u | %u |\n", wt->depth_err_max, wt->depth_err_mean, wt->double_hits,
                c[i].cell[STAB_CRACK_FREE][STAB_DOUBLE_WT].double_hits);
    }
}
