/*
 * roles.h - the table of the chip roles built into this emulator (role_*.c): what
 * PROGRAM may load into a chip.  The chip runtime (emulator/sim/chip.h) takes the
 * lookup as a parameter, so the runtime does not depend on the roles above it.
 */
#ifndef TM3_ROLES_H
#define TM3_ROLES_H

#include "chip.h"

/* The roles built in (role_*.c). */
extern const struct chip_role_ops role_linktest_ops, role_isect_ops, role_jig_ops, role_hier_ops, role_shader_ops;

/* The fields of a role's operations whose functions follow the naming PREFIX_program,
 * PREFIX_begin, PREFIX_window, PREFIX_next, PREFIX_next_send, PREFIX_reaction and
 * PREFIX_end (chip.h, struct chip_role_ops, says what each does). */
#define CHIP_ROLE_OPS_FIELDS(prefix, role_number, state_type)                                      \
    .role = (role_number), .state_bytes = sizeof(state_type), .program = prefix##_program,         \
    .run_begin = prefix##_begin, .run_window = prefix##_window, .next_event = prefix##_next,       \
    .next_send = prefix##_next_send, .reaction = prefix##_reaction, .run_end = prefix##_end

/* The operations of role `role` (TM3_ROLE_*), NULL if it is not built in. */
const struct chip_role_ops *chip_role_find(uint32_t role);

#endif /* TM3_ROLES_H */
