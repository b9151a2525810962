# docs/results/enhanced.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/enhanced.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/enhanced.png'
DAT = 'docs/results/enhanced.dat'
set title 'Enhanced system: paper Table 2 against the emulated enhanced profile (324x324)'
set ylabel 'hardware time (ms)'
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set key left top
set yrange [0:*]
plot DAT using 2:xtic(1) title 'paper Table 2 (projected)', \
     '' using 3 title 'ours: --profile enhanced', \
     '' using 4 title 'ours: prototype / 12 (perfect scaling)'
