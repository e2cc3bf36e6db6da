; tests/cnc/crossfeed.nc -- surface grinding across the workpiece's width with cross-feed
; (docs/cnc.md): the 57 mm wheel steps 40 mm per stroke from X0 to X153 (210 - 57, the
; last stroke flush with the far edge), 2 passes of 5 um and a spark-out pass, one-way
; strokes at 10 m/min with the wheel lifted 0.5 mm on the return, 1490 rpm.
%
G21 G90
G0 Z2
G0 X0 Y-20
M3 S1490
G1 Z0 F60
G178 U-20 V280 Z-0.01 I0.005 Q40 X153 P1 F10000 D1 R0.5
G0 Z5
M5
M30
%
