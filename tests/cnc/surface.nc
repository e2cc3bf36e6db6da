; tests/cnc/surface.nc -- plunge surface grinding of the paper's workpiece (docs/cnc.md):
; a = 10 um per pass, 3 passes + 1 spark-out, table 5 m/min, wheel 1322 rpm.
; Machine coordinates in mm: X along the wheel axis (0..210 across the workpiece), Y the
; table (0..260 along it), Z up with z = 0 the workpiece's top face.
%
G21 G90                     (mm, absolute)
G0 Z2                       (wheel 2 mm above the top face)
G0 X0 Y-20                  (the stroke's start: 20 mm before the workpiece)
M3 S1322                    (wheel on; the axes wait until it is at speed)
G1 Z0 F60                   (down to the top face, 1 mm/s)
; the cycle: strokes between Y-20 and Y280 (20 mm over-run each end), final depth
; 0.03 mm in passes of 0.01 mm, 1 spark-out pass, table feed 5000 mm/min,
; reciprocating, plunge (no cross-feed), the wheel lifted 1 mm at the end
G178 U-20 V280 Z-0.03 I0.01 P1 F5000 R1
G0 Z5                       (clear)
M5
M30
%
