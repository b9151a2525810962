/* test_list.h - the one list of tests: TEST_ENTRY(name, timeout in seconds).
 * Each names a function TM3_TEST(name) in some tests/test_*.c file. */

/* spine: links, sync, SRAM, board, host link, driver, tool (tests/test_spine.c) */
/* SPINE-TESTS */

/* datapath arithmetic and scene compiler (tests/test_isect.c) */
/* ISECT-TESTS */
