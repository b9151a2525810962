#!/bin/sh
# run.sh BUILD SECONDS TARGET... - replay and fuzz each libFuzzer target (make fuzz,
# make fuzz-smoke).  For each TARGET: first every reproducer in
# tests/fuzz/regress/TARGET/ is run once (each one a crash that was fixed), then the
# fuzzer runs for SECONDS from the seeds in tests/fuzz/corpus/TARGET/ (read-only)
# plus a working corpus BUILD/corpus/TARGET/ that persists between runs.  Crashes go
# to BUILD/artifacts/TARGET/, the log to BUILD/logs/TARGET.log.  One worker per
# target (-jobs is not used: the machine is shared).  tests/fuzz/TARGET.dict is the
# target's dictionary, tests/fuzz/TARGET.lsan its LeakSanitizer suppressions.
# Targets named in $FUZZ_REPLAY_ONLY are replayed (reproducers and seeds), not fuzzed.
# Prints a line per target (executions, exec/s, coverage, corpus) and exits 1 if any
# target failed.
set -u
build=$1 seconds=$2
shift 2
here=$(dirname "$0")
fail=0
printf '%-10s %10s %8s %6s %7s %7s  %s\n' target execs exec/s cov ft corpus result
for t in "$@"; do
    bin=$build/fuzz_$t
    mkdir -p "$build/corpus/$t" "$build/artifacts/$t" "$build/logs"
    log=$build/logs/$t.log
    : >"$log"
    dict=
    [ -f "$here/$t.dict" ] && dict=-dict=$here/$t.dict
    supp=
    [ -f "$here/$t.lsan" ] && supp=suppressions=$here/$t.lsan
    export LSAN_OPTIONS="$supp"
    result=ok
    if [ -d "$here/regress/$t" ] && [ -n "$(ls "$here/regress/$t")" ]; then
        if ! "$bin" $dict -runs=1 "$here/regress/$t"/* >>"$log" 2>&1; then
            result="REGRESSION (see $log)"
            fail=1
        fi
    fi
    case " ${FUZZ_REPLAY_ONLY:-} " in
    *" $t "*)
        # replay only: the reproducers above and the seeds, no fuzzing
        if [ "$result" = ok ] && ! "$bin" $dict -runs=0 "$here/corpus/$t" >>"$log" 2>&1; then
            result="SEED FAILS (see $log)"
            fail=1
        fi
        [ "$result" = ok ] && result="ok (replayed only)"
        ;;
    esac
    if [ "$result" = ok ]; then
        if ! "$bin" $dict -max_total_time="$seconds" -timeout=25 -rss_limit_mb=4096 -print_final_stats=1 \
            -artifact_prefix="$build/artifacts/$t/" "$build/corpus/$t" "$here/corpus/$t" >>"$log" 2>&1; then
            result="CRASH (see $log and $build/artifacts/$t/)"
            fail=1
        fi
    fi
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    corp=$(grep -o 'corp: [0-9]*/[0-9a-zA-Z]*' "$log" | tail -1 | cut -d' ' -f2)
    printf '%-10s %10s %8s %6s %7s %7s  %s\n' "$t" "${execs:--}" "${rate:--}" "${cov:--}" "${ft:--}" "${corp:--}" "$result"
done
exit $fail
