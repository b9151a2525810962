/*
 * vec3.h - the double-precision 3-vector operations the host's camera (render.c),
 * its references (reftrace.c) and the POV-Ray export share, so that each computes
 * the same camera basis bit for bit from one definition.
 */
#ifndef TM3_VEC3_H
#define TM3_VEC3_H

#include <math.h>

/* o = a x b (o must not alias a or b). */
static inline void vec3_cross(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

/* v / |v| in place; -1 (v unchanged) when |v| is 0 or not finite. */
static inline int vec3_normalize(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(n > 0) || !isfinite(n)) return -1;
    for (int i = 0; i < 3; i++) v[i] /= n;
    return 0;
}

#endif /* TM3_VEC3_H */
