"""The suite runs the model in-process the way the programs do (crane_brake_sim.process):
one BLAS thread and freed heap kept, set before any test module imports numpy."""
from crane_brake_sim.process import prepare_process

prepare_process()
