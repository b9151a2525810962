/*
 * outpath.h - the one check every host tool makes before long work that ends in
 * writing a file: can a file be created next to `path`?  So a typo in an output
 * name fails at once, not after a render or a POV-Ray run.
 */
#ifndef OUTPATH_H
#define OUTPATH_H

#include <stddef.h>

/* Is the directory that would hold path a writable directory?  0, or -1 with
 * "cannot write 'PATH': ..." in err. */
int outpath_dir_writable(const char *path, char *err, size_t errlen);

#endif
