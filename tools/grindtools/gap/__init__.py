"""The model-gap workflow (./grind gap, ./grind gap-make): where simulation and measurement
disagree, which missing physical effect explains it, and its fitted parameters.

Data side: dataset.py reads a measured dataset, an LCM log of a co-simulation or a
./grind sim run folder into one validated Dataset; chain.py is the measurement chain both
ways (clean: offsets, drift, spikes, noise out of a record; record / measure: a simulated
force through the same DAQ, anti-alias filter and decimation); make.py writes datasets in
the measured format with this project's simulator (docs/gapdata.md).
"""
