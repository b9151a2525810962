# docs/results/pattern.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/pattern.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/pattern.png'
DAT = 'docs/results/pattern.dat'
set title 'Hardware time per scene, normalised to landscape-a (prototype, 50 MHz)'
set ylabel 'time / landscape-a time'
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set key left top
set yrange [0:*]
plot DAT using 2:xtic(1) title 'paper Table 1', \
     '' using 3 title 'ours 324x324', \
     '' using 4 title 'ours 512x512'
