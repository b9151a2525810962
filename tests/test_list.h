/* test_list.h - the one list of tests: TEST_ENTRY(name, timeout in seconds).
 * Each names a function TM3_TEST(name) in some tests/test_*.c file. */

/* spine: links, sync, SRAM, board, host link, driver, tool (tests/test_spine.c) */
/* SPINE-TESTS */
TEST_ENTRY(link_timing, 10)
TEST_ENTRY(link_ring_fifo_and_full, 10)
TEST_ENTRY(sync_deterministic_across_processes, 60)
TEST_ENTRY(sync_abort_releases_waiters, 10)
TEST_ENTRY(sync_broken_lookahead_is_an_error, 10)
TEST_ENTRY(answers_unchanged, 240)
TEST_ENTRY(answers_unchanged_under_jitter, 240)
TEST_ENTRY(board_linktest_closed_form, 60)
TEST_ENTRY(board_cycle_deterministic, 60)
TEST_ENTRY(board_role_error_faults_chip, 30)
TEST_ENTRY(board_link_overflow_is_an_error, 30)
TEST_ENTRY(board_socket_files, 30)
TEST_ENTRY(board_conformance, 120)
TEST_ENTRY(render_brute_force_bit_exact, 120)
TEST_ENTRY(render_brute_force_cycle_model, 60)
TEST_ENTRY(render_number_formats, 120)
TEST_ENTRY(render_tiles, 120)

/* datapath arithmetic and scene compiler (tests/test_isect.c) */
/* ISECT-TESTS */
TEST_ENTRY(isect_pipe_matches_ref, 300)
TEST_ENTRY(isect_narrow_divider, 120)
TEST_ENTRY(isect_ref_matches_oracle, 300)
TEST_ENTRY(isect_fixed_vs_double, 300)
TEST_ENTRY(isect_shared_edge, 30)
TEST_ENTRY(isect_through_vertex, 30)
TEST_ENTRY(isect_parallel_ray, 30)
TEST_ENTRY(isect_degenerate_triangle, 30)
TEST_ENTRY(isect_largest_triangle_each_scale, 30)
TEST_ENTRY(isect_world_extremes, 30)
TEST_ENTRY(isect_overflow_detected, 30)
TEST_ENTRY(isect_quotient_saturates, 30)
TEST_ENTRY(isect_nearest_rules, 30)
TEST_ENTRY(isect_group_run_cycles, 120)
TEST_ENTRY(isect_fast_matches_ref, 120)
TEST_ENTRY(isect_fast_coverage, 30)
TEST_ENTRY(scene_formats_roundtrip, 60)
TEST_ENTRY(mesh_load_obj, 30)
TEST_ENTRY(mesh_load_ply, 30)
TEST_ENTRY(mesh_missing_file, 30)
TEST_ENTRY(mesh_garbage_file, 30)
TEST_ENTRY(scene_too_big, 60)
TEST_ENTRY(scene_refuses_triangle, 30)
TEST_ENTRY(cmd_compile_output, 30)

/* host driver library and the tm3 tool (tests/test_tool.c) */
/* TOOL-TESTS */
TEST_ENTRY(tool_info_json_embedded, 10)
TEST_ENTRY(tool_info_board_socket, 15)
TEST_ENTRY(tool_info_chip_error_text, 60)
TEST_ENTRY(tool_emu_sigterm, 10)
TEST_ENTRY(tool_emu_sigint, 10)
TEST_ENTRY(tool_chip_kill_info, 10)
TEST_ENTRY(tool_reset_dead_chip, 60)
TEST_ENTRY(tool_chip_kill_selftest, 15)
TEST_ENTRY(tool_kill9_embedded, 15)
TEST_ENTRY(tool_dma_roundtrip, 20)
TEST_ENTRY(tool_driver_chip_death, 10)
TEST_ENTRY(tool_selftest, 40)
TEST_ENTRY(tool_bad_usage, 20)
TEST_ENTRY(tool_driver_fake_board, 10)
TEST_ENTRY(tool_cli_messages, 60)
TEST_ENTRY(tool_emu_bad_fd, 15)
TEST_ENTRY(tool_conformance_no_board, 15)

/* image writer over OpenImageIO (tests/test_image.c) */
/* IMAGE-TESTS */
TEST_ENTRY(image_png_roundtrip, 30)
TEST_ENTRY(image_tiff_roundtrip, 30)
TEST_ENTRY(image_exr_channels, 30)
TEST_ENTRY(image_unknown_extension, 10)
TEST_ENTRY(image_unwritable_path, 10)
TEST_ENTRY(image_bad_dimensions, 10)

/* stability where methods fail, issue 14 (tests/test_stability.c) */
TEST_ENTRY(mesh_load_joins_only_equal, 10)
TEST_ENTRY(mesh_load_reports_far_and_dropped, 10)
TEST_ENTRY(mesh_load_warnings_in_tools, 30)
TEST_ENTRY(mismatch_split_classes, 10)
TEST_ENTRY(render_mismatch_split, 60)

/* built-in test scenes of the paper's Table 1 (tests/test_scenes.c) */
/* SCENE-TESTS */
TEST_ENTRY(scenes_table, 10)
TEST_ENTRY(scenes_triangle_counts, 30)
TEST_ENTRY(scenes_deterministic, 30)
TEST_ENTRY(scenes_geometry_valid, 30)
TEST_ENTRY(scenes_sphere_closed, 10)
TEST_ENTRY(scenes_camera, 30)
TEST_ENTRY(scenes_unknown_name, 10)
TEST_ENTRY(scenes_obj_roundtrip, 30)
TEST_ENTRY(scenes_compile, 60)

/* double-precision reference tracer (tests/test_reftrace.c) */
/* REFTRACE-TESTS */
TEST_ENTRY(reftrace_matches_brute_random, 60)
TEST_ENTRY(reftrace_matches_brute_scenes, 120)
TEST_ENTRY(reftrace_view_matches_render_reference, 60)
TEST_ENTRY(reftrace_shared_edge_tie, 10)
TEST_ENTRY(reftrace_shared_vertex_tie, 10)
TEST_ENTRY(reftrace_refuses_bad_mesh, 10)
TEST_ENTRY(reftrace_refuses_bad_view, 10)
TEST_ENTRY(reftrace_mismatch_fraction, 10)

/* bounding-hierarchy builder and traversal reference (tests/test_hier_build.c) */
/* HIER-BUILD-TESTS */
TEST_ENTRY(hier_build_random_meshes, 60)
TEST_ENTRY(hier_build_options, 60)
TEST_ENTRY(hier_build_flat_and_huge_boxes, 30)
TEST_ENTRY(hier_build_deterministic, 60)
TEST_ENTRY(hier_build_too_big, 60)
TEST_ENTRY(hier_build_traversal_random, 120)
TEST_ENTRY(hier_build_trace_rules, 10)
TEST_ENTRY(hier_build_exact_edge_exit, 10)
TEST_ENTRY(hier_build_box_entry, 60)
TEST_ENTRY(hier_build_scene_landscape_a, 120)
TEST_ENTRY(hier_build_scene_landscape_b, 120)
TEST_ENTRY(hier_build_scene_rainstorm, 120)
TEST_ENTRY(hier_build_scene_sphere, 120)
TEST_ENTRY(hier_build_scene_tm3_model, 120)

/* bounding hierarchy unit on the board against the software traversal (tests/test_hier.c) */
/* HIER-UNIT-TESTS */
TEST_ENTRY(hier_unit_random_mesh, 120)
TEST_ENTRY(hier_unit_sphere_scene, 120)
TEST_ENTRY(hier_unit_tm3_model_scene, 120)
TEST_ENTRY(hier_unit_rainstorm_scene, 120)
TEST_ENTRY(hier_two_controllers, 120)
TEST_ENTRY(hier_unit_narrow_divider, 300)

/* the shader chip and `tm3 render` end to end (tests/test_render.c, tests/test_render_cmd.c) */
/* RENDER-CMD-TESTS */
TEST_ENTRY(render_shader_bit_exact, 60)
TEST_ENTRY(render_shader_tiles, 60)
TEST_ENTRY(render_shader_cycle_model, 60)
TEST_ENTRY(render_shader_faults, 60)
TEST_ENTRY(render_format_refusals, 60)
TEST_ENTRY(render_cmd_scenes_paper, 90)
TEST_ENTRY(render_cmd_scenes_exact, 90)
TEST_ENTRY(render_cmd_brute_force, 90)
TEST_ENTRY(render_cmd_exr_channels, 60)
TEST_ENTRY(render_cmd_mesh_file, 60)
TEST_ENTRY(render_cmd_errors, 90)
TEST_ENTRY(render_cmd_help_and_progress, 90)
TEST_ENTRY(render_cmd_trace_changes_nothing, 120)
TEST_ENTRY(render_cmd_profile_enhanced, 120)
TEST_ENTRY(render_cmd_number_formats, 120)
TEST_ENTRY(render_cmd_without_image_module, 60)
TEST_ENTRY(render_cmd_link_latency, 120)
TEST_ENTRY(render_cmd_sync_stats, 120)
TEST_ENTRY(render_cmd_quantum, 120)
TEST_ENTRY(render_cmd_untimed_same_counts, 120)
TEST_ENTRY(render_cmd_fidelity_auto, 180)

/* POV-Ray export and comparison (tests/test_pov.c) */
/* POV-TESTS */
TEST_ENTRY(pov_camera_rays_match_reference, 10)
TEST_ENTRY(pov_stats_parse, 10)
TEST_ENTRY(pov_mask_counts, 10)
TEST_ENTRY(pov_export_renders, 30)
TEST_ENTRY(pov_silhouette_landscape_a, 60)
TEST_ENTRY(pov_silhouette_landscape_b, 60)
TEST_ENTRY(pov_silhouette_rainstorm, 60)
TEST_ENTRY(pov_silhouette_sphere, 30)
TEST_ENTRY(pov_silhouette_tm3_model, 30)
TEST_ENTRY(pov_orientation_upper_left, 30)
TEST_ENTRY(pov_silhouette_wide_image, 30)
TEST_ENTRY(pov_errors, 30)
TEST_ENTRY(pov_timeout, 30)
TEST_ENTRY(pov_tool_export, 60)

/* inter-chip and host-link traffic tracing (tests/test_trace.c) */
/* TRACE-TESTS */
TEST_ENTRY(trace_on_off_identical, 120)
TEST_ENTRY(trace_backpressure, 120)
TEST_ENTRY(trace_filters, 60)
TEST_ENTRY(trace_ring_mode, 60)
TEST_ENTRY(trace_deterministic, 60)
TEST_ENTRY(trace_pcap_tshark, 60)
TEST_ENTRY(trace_vcd_reader, 60)
TEST_ENTRY(trace_json_python, 60)
TEST_ENTRY(trace_summary_closed_form, 60)
TEST_ENTRY(trace_render_summary, 120)
TEST_ENTRY(trace_refusals, 60)

/* defects found by fuzzing, and the seams the fuzzers drive (tests/test_fuzz_regress.c) */
/* FUZZ-REGRESS-TESTS */
TEST_ENTRY(fuzz_regress_dma_ctrl_refused_start, 20)
TEST_ENTRY(fuzz_regress_frame_checks, 10)
TEST_ENTRY(fuzz_regress_mesh_load_memory, 10)
TEST_ENTRY(fuzz_regress_ply_header_without_end, 10)
TEST_ENTRY(fuzz_regress_ply_declared_counts, 10)
TEST_ENTRY(fuzz_regress_ply_element_twice, 10)
TEST_ENTRY(fuzz_regress_ply_list_counts, 10)
TEST_ENTRY(fuzz_regress_ply_face_without_vertices, 10)
TEST_ENTRY(fuzz_regress_mesh_colours_clamped, 10)

/* injected faults, security checks and a short soak against real boards (tests/test_faults.c) */
/* FAULT-TESTS */
TEST_ENTRY(faults_chip_kill_mid_render, 90)
TEST_ENTRY(faults_chip_hung_resumed, 90)
TEST_ENTRY(faults_chip_late_reply, 120)
TEST_ENTRY(faults_chip_hung_reset, 120)
TEST_ENTRY(faults_chip_hung_killed, 90)
TEST_ENTRY(faults_host_gone_mid_dma, 60)
TEST_ENTRY(faults_host_killed_mid_render, 60)
TEST_ENTRY(faults_two_hosts, 60)
TEST_ENTRY(faults_board_crash_restart, 60)
TEST_ENTRY(faults_corrupt_sram, 180)
TEST_ENTRY(faults_security_socket_mode, 20)
TEST_ENTRY(faults_security_windows, 20)
TEST_ENTRY(faults_security_descriptors, 20)
TEST_ENTRY(faults_soak_short, 180)
