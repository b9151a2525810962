# docs/results/speedup.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/speedup.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/speedup.png'
DAT = 'docs/results/speedup.dat'
set title 'Hardware (prototype, 50 MHz) against POV-Ray: speedup = software time / hardware time'
set ylabel 'speedup (log scale)'
set logscale y
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set key right top
set yrange [0.01:100]
set arrow from graph 0, first 1 to graph 1, first 1 nohead dt 2
plot DAT using 2:xtic(1) title 'paper: POV-Ray 3.1, 2 GHz P4', \
     '' using 3 title 'today: POV-Ray 3.7 (parse+trace CPU), 324x324', \
     '' using 4 title 'today: POV-Ray 3.7 (parse+trace CPU), 512x512'
