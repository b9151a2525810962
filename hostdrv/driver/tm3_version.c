/*
 * tm3_version.c - tm3_version(), the run-time side of tm3_version.h.
 */
#include "tm3_version.h"

const char *tm3_version(void) { return TM3_VERSION_STRING; }
