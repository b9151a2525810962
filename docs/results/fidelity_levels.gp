# docs/results/fidelity_levels.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/fidelity_levels.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/fidelity_levels.png'
DAT = 'docs/results/fidelity_levels.dat'
set title 'Wall time against timing error per fidelity level (128x128; exact and untimed plotted at 0.01 %)'
set xlabel 'board wall seconds (log scale)'
set ylabel 'timing error vs the cycle-exact run, % (log scale)'
set logscale x
set logscale y
set grid
set key outside right
plot DAT using ($4 >= 0 && strcol(1) eq 'landscape-a' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) with linespoints lc 1 pt 7 title 'landscape-a: exact and quanta', DAT using ($4 < 0 && strcol(1) eq 'landscape-a' ? $3 : 1/0):(0.01) with points lc 1 pt 5 ps 1.6 title 'landscape-a: untimed (no cycles)', DAT using ($4 >= 0 && strcol(1) eq 'landscape-b' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) with linespoints lc 2 pt 7 title 'landscape-b: exact and quanta', DAT using ($4 < 0 && strcol(1) eq 'landscape-b' ? $3 : 1/0):(0.01) with points lc 2 pt 5 ps 1.6 title 'landscape-b: untimed (no cycles)', DAT using ($4 >= 0 && strcol(1) eq 'rainstorm' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) with linespoints lc 3 pt 7 title 'rainstorm: exact and quanta', DAT using ($4 < 0 && strcol(1) eq 'rainstorm' ? $3 : 1/0):(0.01) with points lc 3 pt 5 ps 1.6 title 'rainstorm: untimed (no cycles)', DAT using ($4 >= 0 && strcol(1) eq 'sphere' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) with linespoints lc 4 pt 7 title 'sphere: exact and quanta', DAT using ($4 < 0 && strcol(1) eq 'sphere' ? $3 : 1/0):(0.01) with points lc 4 pt 5 ps 1.6 title 'sphere: untimed (no cycles)', DAT using ($4 >= 0 && strcol(1) eq 'tm3-model' ? $3 : 1/0):($4 >= 0 ? ($4 > 0.01 ? $4 : 0.01) : 1/0) with linespoints lc 5 pt 7 title 'tm3-model: exact and quanta', DAT using ($4 < 0 && strcol(1) eq 'tm3-model' ? $3 : 1/0):(0.01) with points lc 5 pt 5 ps 1.6 title 'tm3-model: untimed (no cycles)'
