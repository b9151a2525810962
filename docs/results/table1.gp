# docs/results/table1.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/table1.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/table1.png'
DAT = 'docs/results/table1.dat'
set title 'Table 1: prototype hardware time at 50 MHz, paper and emulated'
set ylabel 'hardware time (ms)'
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set key left top
set yrange [0:*]
plot DAT using 2:xtic(1) title 'paper (resolution not stated)', \
     '' using 3 title 'ours 324x324', \
     '' using 4 title 'ours 512x512'
