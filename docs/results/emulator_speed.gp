# docs/results/emulator_speed.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/emulator_speed.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/emulator_speed.png'
DAT = 'docs/results/emulator_speed.dat'
set title 'Emulator speed: emulated cycles per host second (fast fidelity, board wall time)'
set ylabel 'million emulated cycles per second'
set y2label 'real-time factor (emulated cycles per second / 50 MHz)'
set format y2 '%.3f'
set style data histograms
set style histogram clustered gap 1
set style fill solid 0.8 border -1
set boxwidth 0.9
set grid ytics
set key left top
set yrange [0:*]
set y2range [0:*]
set link y2 via y/50 inverse y*50
set y2tics
set ytics nomirror
plot DAT using 2:xtic(1) title '324x324', '' using 3 title '512x512'
