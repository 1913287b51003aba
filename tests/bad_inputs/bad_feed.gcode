; a feed rate of zero cannot move the nozzle
G21
G90
G1 X10 Y10 Z1 F0
G1 X20 E1
