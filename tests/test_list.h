/* test_list.h - the one list of tests: TEST_ENTRY(name, timeout in seconds).
 * Each names a function TM3_TEST(name) in some tests/test_*.c file. */

/* spine: links, sync, SRAM, board, host link, driver, tool (tests/test_spine.c) */
/* SPINE-TESTS */
TEST_ENTRY(link_timing, 10)
TEST_ENTRY(link_ring_fifo_and_full, 10)
TEST_ENTRY(barrier_deterministic_across_processes, 60)
TEST_ENTRY(barrier_abort_releases_waiters, 10)

/* datapath arithmetic and scene compiler (tests/test_isect.c) */
/* ISECT-TESTS */
