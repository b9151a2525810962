# docs/results/number_formats.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/number_formats.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/number_formats.png'
DAT = 'docs/results/number_formats.dat'
set terminal pngcairo size 1350,480 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/number_formats.png'
set multiplot layout 1,3 title 'Number formats, 128x128, paper rule (one format changed at a time)'
set grid
set key top right font ',8'
set xlabel 'ray direction bits (--dir-bits)'
set ylabel 'pixels differing from the double reference (%)'
set xrange [3:17]
plot DAT index 0 using 1:2 with linespoints lw 2 pt 4 title 'landscape-a', DAT index 2 using 1:2 with linespoints lw 2 pt 5 title 'landscape-b', DAT index 4 using 1:2 with linespoints lw 2 pt 6 title 'rainstorm', DAT index 6 using 1:2 with linespoints lw 2 pt 7 title 'sphere', DAT index 8 using 1:2 with linespoints lw 2 pt 8 title 'tm3-model'
set xlabel 'divider quotient bits (--div-bits)'
set ylabel 'mean relative depth error (log)'
set logscale y
set xrange [15:32]
plot DAT index 1 using 1:2 with linespoints lw 2 pt 4 title 'landscape-a', DAT index 3 using 1:2 with linespoints lw 2 pt 5 title 'landscape-b', DAT index 5 using 1:2 with linespoints lw 2 pt 6 title 'rainstorm', DAT index 7 using 1:2 with linespoints lw 2 pt 7 title 'sphere', DAT index 9 using 1:2 with linespoints lw 2 pt 8 title 'tm3-model'
unset logscale y
set ylabel 'hardware time relative to the 31-bit divider'
set key bottom right font ',8'
plot DAT index 1 using 1:3 with linespoints lw 2 pt 4 lc 1 title 'LA, 2 controllers', DAT index 3 using 1:3 with linespoints lw 2 pt 5 lc 2 title 'LB, 2 controllers', DAT index 5 using 1:3 with linespoints lw 2 pt 6 lc 3 title 'RS, 2 controllers', DAT index 7 using 1:3 with linespoints lw 2 pt 7 lc 4 title 'SP, 2 controllers', DAT index 9 using 1:3 with linespoints lw 2 pt 8 lc 5 title 'TM, 2 controllers', DAT index 1 using 1:4 with points ps 2 pt 4 lc 1 title 'LA, 1 controller', DAT index 3 using 1:4 with points ps 2 pt 5 lc 2 title 'LB, 1 controller', DAT index 5 using 1:4 with points ps 2 pt 6 lc 3 title 'RS, 1 controller', DAT index 7 using 1:4 with points ps 2 pt 7 lc 4 title 'SP, 1 controller', DAT index 9 using 1:4 with points ps 2 pt 8 lc 5 title 'TM, 1 controller'
unset multiplot
