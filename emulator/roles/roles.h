/*
 * roles.h - the table of the chip roles built into this emulator (role_*.c): what
 * PROGRAM may load into a chip.  The chip runtime (emulator/sim/chip.h) takes the
 * lookup as a parameter, so the runtime does not depend on the roles above it.
 */
#ifndef TM3_ROLES_H
#define TM3_ROLES_H

#include "chip.h"

/* The operations of role `role` (TM3_ROLE_*), NULL if it is not built in. */
const struct chip_role_ops *chip_role_find(uint32_t role);

#endif /* TM3_ROLES_H */
