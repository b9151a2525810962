# docs/results/fit_resolution.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/fit_resolution.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/fit_resolution.png'
DAT = 'docs/results/fit_resolution.dat'
set title 'landscape-a: hardware time at 50 MHz against image size (prototype, paper rule, 2 controllers)'
set xlabel 'pixels (square images)'
set ylabel 'emulated hardware time (ms)'
set key left top
set grid
a = 726493.678899087; b = 131.38937685905245
set xrange [0:288358]
set arrow from 104830, graph 0 to 104830, graph 1 nohead dt 2
set label 'fit: 324x324' at 104830, graph 0.92 offset 1,0
plot (a + b*x)/50e3 title 'fit: cycles = a + b * pixels' lw 2, \
     290 title 'paper: 0.29 s' dt 3 lw 2, \
     DAT using 1:3 with points pt 7 ps 1.5 title 'measured'
