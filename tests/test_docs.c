/*
 * test_docs.c - the documentation names files that exist.  Every `path` in
 * backticks in README.md and the pages docs/NAME.md that starts with one of the project's
 * folders (emulator/, hostdrv/, protocol/, scenes/, tests/, tools/, docs/) must
 * name a file or folder of the tree, or, with *, [ch] or {a,b}, match at least one.
 * A re-cut that moves a file and leaves a page pointing at the old place fails
 * here.  docs/changelog.md is left out: it tells where files were then.
 * Spans with a placeholder in capitals (tests/fuzz/fuzz_NAME.c) are not paths.
 */
#include "tm3test.h"

#include <ctype.h>
#include <errno.h>
#include <glob.h>
#include <limits.h>
#include <stdlib.h>

static const char *const top_dirs[] = {"emulator/", "hostdrv/", "protocol/", "scenes/", "tests/", "tools/", "docs/"};

/* Does the span [s, s + n) start with one of the project's folders? */
static int starts_with_top_dir(const char *s, size_t n)
{
    for (size_t k = 0; k < sizeof top_dirs / sizeof top_dirs[0]; k++) {
        size_t d = strlen(top_dirs[k]);
        if (n > d && !strncmp(s, top_dirs[k], d)) return 1;
    }
    return 0;
}

/* A placeholder such as NAME or N in a path: a run of two or more capitals, or one
 * capital standing alone between separators. */
static int has_placeholder(const char *p)
{
    for (const char *q = p; *q; q++) {
        if (!isupper((unsigned char)*q)) continue;
        int before = q == p || !isalnum((unsigned char)q[-1]);
        if (isupper((unsigned char)q[1]) || (before && !isalnum((unsigned char)q[1]))) return 1;
    }
    return 0;
}

/* The path part of a span: up to the first character that cannot be in a path here
 * (a ':' line number, a space, a parenthesis). */
static void path_of(const char *s, size_t n, char *out, size_t len)
{
    size_t k = 0;
    while (k < n && k + 1 < len && (isalnum((unsigned char)s[k]) || strchr("_./*{},-+[]", s[k]))) {
        out[k] = s[k];
        k++;
    }
    out[k] = 0;
    while (k > 0 && (out[k - 1] == '.' || out[k - 1] == ',')) out[--k] = 0; /* sentence punctuation */
}

/* Check every backticked path of one page; the number of paths checked. */
static size_t check_page(const char *rel, const char *root)
{
    char *text = tm3test_read_text(tm3test_repo_path(rel));
    size_t checked = 0, line = 1;
    for (char *p = text; *p; p++) {
        if (*p == '\n') line++;
        if (*p != '`') continue;
        char *end = strchr(p + 1, '`');
        if (!end) break;
        size_t n = (size_t)(end - p - 1);
        if (!memchr(p + 1, '\n', n) && starts_with_top_dir(p + 1, n)) {
            char rel_path[512], full[1024];
            path_of(p + 1, n, rel_path, sizeof rel_path);
            if (!has_placeholder(rel_path)) {
                snprintf(full, sizeof full, "%s/%s", root, rel_path);
                glob_t g;
                int rc = glob(full, GLOB_BRACE | GLOB_NOSORT, NULL, &g);
                size_t found = rc == 0 ? g.gl_pathc : 0;
                globfree(&g);
                if (!found) TM3_FAIL("%s:%zu names `%s`, which is not in the tree", rel, line, rel_path);
                checked++;
            }
        }
        for (char *q = p + 1; q < end; q++) line += *q == '\n';
        p = end;
    }
    free(text);
    return checked;
}

TM3_TEST(docs_paths_exist)
{
    char root[PATH_MAX];
    if (!realpath(tm3test_repo_path("."), root)) TM3_FAIL("repository root: %s", strerror(errno));
    char pattern[PATH_MAX + 16];
    snprintf(pattern, sizeof pattern, "%s/docs/*.md", root);
    glob_t g;
    if (glob(pattern, 0, NULL, &g) != 0 || g.gl_pathc == 0) TM3_FAIL("no pages match %s", pattern);
    size_t checked = check_page("README.md", root), pages = 1;
    for (size_t k = 0; k < g.gl_pathc; k++) {
        const char *name = strrchr(g.gl_pathv[k], '/') + 1;
        if (!strcmp(name, "changelog.md")) continue;
        char rel[300];
        snprintf(rel, sizeof rel, "docs/%s", name);
        checked += check_page(rel, root);
        pages++;
    }
    globfree(&g);
    if (checked < 50) TM3_FAIL("only %zu paths in %zu pages: is the scan broken?", checked, pages);
}
