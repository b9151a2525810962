# docs/results/levels_image_error.gp: written by tools/results.py; run from the repository root:
#   gnuplot docs/results/levels_image_error.gp
set terminal pngcairo size 900,520 font 'DejaVu Sans,10' noenhanced
set output 'docs/results/levels_image_error.png'
DAT = 'docs/results/levels_image_error.dat'
set title 'Wall time against image error (128x128): fidelity levels keep the image, number formats change it'
set xlabel 'board wall seconds (log scale)'
set ylabel 'pixels naming another triangle than the double reference, %'
set logscale x
set grid
set key outside right
plot DAT using (strcol(1) eq 'landscape-a' && strcol(2) eq 'level' ? $4 : 1/0):5 with points lc 1 pt 7 ps 1.3 title 'landscape-a: fidelity levels (one image)', DAT using (strcol(1) eq 'landscape-a' && strcol(2) eq 'format' ? $4 : 1/0):5 with points lc 1 pt 4 title 'landscape-a: number formats (5b)', DAT using (strcol(1) eq 'landscape-b' && strcol(2) eq 'level' ? $4 : 1/0):5 with points lc 2 pt 7 ps 1.3 title 'landscape-b: fidelity levels (one image)', DAT using (strcol(1) eq 'landscape-b' && strcol(2) eq 'format' ? $4 : 1/0):5 with points lc 2 pt 4 title 'landscape-b: number formats (5b)', DAT using (strcol(1) eq 'rainstorm' && strcol(2) eq 'level' ? $4 : 1/0):5 with points lc 3 pt 7 ps 1.3 title 'rainstorm: fidelity levels (one image)', DAT using (strcol(1) eq 'rainstorm' && strcol(2) eq 'format' ? $4 : 1/0):5 with points lc 3 pt 4 title 'rainstorm: number formats (5b)', DAT using (strcol(1) eq 'sphere' && strcol(2) eq 'level' ? $4 : 1/0):5 with points lc 4 pt 7 ps 1.3 title 'sphere: fidelity levels (one image)', DAT using (strcol(1) eq 'sphere' && strcol(2) eq 'format' ? $4 : 1/0):5 with points lc 4 pt 4 title 'sphere: number formats (5b)', DAT using (strcol(1) eq 'tm3-model' && strcol(2) eq 'level' ? $4 : 1/0):5 with points lc 5 pt 7 ps 1.3 title 'tm3-model: fidelity levels (one image)', DAT using (strcol(1) eq 'tm3-model' && strcol(2) eq 'format' ? $4 : 1/0):5 with points lc 5 pt 4 title 'tm3-model: number formats (5b)'
