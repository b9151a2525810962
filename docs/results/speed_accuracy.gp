# docs/results/speed_accuracy.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/speed_accuracy.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/speed_accuracy.png'
DAT = 'docs/results/speed_accuracy.dat'
set terminal pngcairo size 1200,560 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/speed_accuracy.png'
set multiplot layout 1,2 title 'Speed against accuracy, 64x64 (labels: LA landscape-a, LB landscape-b, RS rainstorm, SP sphere, TM tm3-model)'
set logscale x
set grid
set ylabel 'pixels differing from the double reference (%, log)'
set logscale y
set key top right font ',9'
set xlabel 'emulator: board wall time (s, log)'
plot DAT index 0 using 2:4 with points pt 1 ps 1.6 lw 2 lc rgb '#9400d3' title 'hierarchy, paper rule, fast', DAT index 1 using 2:4 with points pt 2 ps 1.6 lw 2 lc rgb '#009e73' title 'hierarchy, paper rule, cycle', DAT index 2 using 2:4 with points pt 4 ps 1.6 lw 2 lc rgb '#56b4e9' title 'hierarchy, exact rule, fast', DAT index 3 using 2:4 with points pt 6 ps 1.6 lw 2 lc rgb '#e69f00' title 'hierarchy, exact rule, cycle', DAT index 4 using 2:4 with points pt 8 ps 1.6 lw 2 lc rgb '#f0e442' title 'brute force, fast', DAT index 5 using 2:4 with points pt 10 ps 1.6 lw 2 lc rgb '#0072b2' title 'brute force, cycle', DAT index 6 using 2:4 with points pt 12 ps 1.6 lw 2 lc rgb '#e51e10' title 'paper rule, 8-bit ray directions', DAT index 7 using 2:4 with points pt 14 ps 1.6 lw 2 lc rgb '#000000' title 'paper rule, 16-bit divider', DAT index 8 using 2:4 with points pt 3 ps 1.6 lw 2 lc rgb '#cc79a7' title 'enhanced, paper rule', DAT index 9 using 2:4 with points pt 5 ps 1.6 lw 2 lc rgb '#8b4513' title 'enhanced, exact rule', DAT index 0 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 1 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 2 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 3 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 4 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 5 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 6 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 7 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 8 using 2:4:1 with labels offset 1.2,0.6 notitle, DAT index 9 using 2:4:1 with labels offset 1.2,0.6 notitle
set xlabel 'emulated hardware time (ms, log; cycle fidelity = fast, not repeated)'
plot DAT index 0 using 3:4 with points pt 1 ps 1.6 lw 2 lc rgb '#9400d3' notitle, DAT index 2 using 3:4 with points pt 4 ps 1.6 lw 2 lc rgb '#56b4e9' notitle, DAT index 4 using 3:4 with points pt 8 ps 1.6 lw 2 lc rgb '#f0e442' notitle, DAT index 6 using 3:4 with points pt 12 ps 1.6 lw 2 lc rgb '#e51e10' notitle, DAT index 7 using 3:4 with points pt 14 ps 1.6 lw 2 lc rgb '#000000' notitle, DAT index 8 using 3:4 with points pt 3 ps 1.6 lw 2 lc rgb '#cc79a7' notitle, DAT index 9 using 3:4 with points pt 5 ps 1.6 lw 2 lc rgb '#8b4513' notitle, DAT index 0 using 3:4:1 with labels offset 1.2,0.6 notitle, DAT index 2 using 3:4:1 with labels offset 1.2,0.6 notitle, DAT index 4 using 3:4:1 with labels offset 1.2,0.6 notitle, DAT index 6 using 3:4:1 with labels offset 1.2,0.6 notitle, DAT index 7 using 3:4:1 with labels offset 1.2,0.6 notitle, DAT index 8 using 3:4:1 with labels offset 1.2,0.6 notitle, DAT index 9 using 3:4:1 with labels offset 1.2,0.6 notitle
unset multiplot
