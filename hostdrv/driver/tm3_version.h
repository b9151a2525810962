/*
 * tm3_version.h - the version of libtm3, the shared library a host program links
 * (the host driver and the render library; `pkg-config --cflags --libs tm3`).  The
 * macros say which version a program was compiled against, tm3_version() which one
 * it runs with.  The major number is the soname's (libtm3.so.MAJOR): it goes up
 * when a public function, structure layout or constant changes incompatibly; the
 * minor number when the API grows; the patch number for fixes alone.  mk/install.mk
 * reads the three numbers from here.
 */
#ifndef TM3_VERSION_H
#define TM3_VERSION_H

#define TM3_VERSION_MAJOR 1
#define TM3_VERSION_MINOR 0
#define TM3_VERSION_PATCH 0
#define TM3_VERSION_STRING "1.0.0"
/* One number to compare: major << 16 | minor << 8 | patch. */
#define TM3_VERSION ((TM3_VERSION_MAJOR << 16) | (TM3_VERSION_MINOR << 8) | TM3_VERSION_PATCH)

/* The version of the library running, "MAJOR.MINOR.PATCH" (static storage);
 * TM3_VERSION_STRING is the one the program was compiled against. */
const char *tm3_version(void);

#endif /* TM3_VERSION_H */
