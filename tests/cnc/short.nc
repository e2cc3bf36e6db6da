; tests/cnc/short.nc -- a short plunge surface grinding programme for the tests and the
; README's example of ./grind cosim --cnc: a 40 mm workpiece, 2 passes of 10 um and a
; spark-out, table 5 m/min, wheel 1322 rpm (docs/cnc.md).
%
G21 G90
G0 Z2
G0 X0 Y-5
M3 S1322
G1 Z0 F60
G178 U-5 V45 Z-0.02 I0.01 P1 F5000 R1
G0 Z5
M5
M30
%
