/*
 * tm3.h - the whole public API of libtm3 in one include: the host driver
 * (tm3drv.h: a board over a socket, USB or embedded; registers, DMA, runs,
 * interrupts, tracing), the render library (render.h, scene_compile.h,
 * hier_build.h, render_hier.h: compile a mesh, build a hierarchy, render on the
 * board and check it against the bit-exact reference), the paper's scenes and the
 * mesh type (scenes.h, mesh.h), the model both sides share (isect.h, isect_wt.h,
 * tm3_render.h), the wire formats (tm3_proto.h, tm3_regs.h, tm3_scene.h,
 * tm3_hier.h, tm3_usb.h) and the version (tm3_version.h).  Installed under
 * include/tm3/; `pkg-config --cflags tm3` puts that folder on the include path,
 * so both #include "tm3.h" and #include <tm3/tm3.h> (with the include root) work.
 */
#ifndef TM3_H
#define TM3_H

#include "tm3_version.h"
#include "tm3_usb.h"
#include "tm3drv.h"
#include "mesh.h"
#include "scenes.h"
#include "scene_compile.h"
#include "render.h"
#include "hier_build.h"
#include "render_hier.h"

#endif /* TM3_H */
