/*
 * roles.c - the role table (roles.h): each chip role's operations, found by the
 * TM3_ROLE_* number the host programs into a chip.
 */
#include "roles.h"

#include <stddef.h>

static const struct chip_role_ops *const role_table[] = {
    &role_linktest_ops,
    &role_isect_ops,
    &role_jig_ops,
    &role_hier_ops,
    &role_shader_ops,
};

const struct chip_role_ops *chip_role_find(uint32_t role)
{
    for (size_t i = 0; i < sizeof role_table / sizeof role_table[0]; i++)
        if (role_table[i]->role == role) return role_table[i];
    return NULL;
}

