# docs/results/emulator_rtf.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/emulator_rtf.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/emulator_rtf.png'
DAT = 'docs/results/emulator_rtf.dat'
set title 'Real-time factor per scene: emulated seconds per wall second (1 = as fast as the prototype)'
set ylabel 'real-time factor (log scale)'
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set key left top
set logscale y
set yrange [0.005:2]
plot DAT using 2:xtic(1) title 'barrier, 256x256', '' using 3 title 'channel clocks, 256x256', '' using 4 title 'barrier, 512x512', '' using 5 title 'channel clocks, 512x512'
