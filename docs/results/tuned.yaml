# Controller tuned by `hyst tune --out docs/results/tuned.yaml`: differential evolution (seed 0,
# popsize 10, maxiter 60; 60 generations, 3663 runs of 20 s) over gains_k=[2.0,2.0]:[40.0,40.0],
# gains_a=[0.1,0.1]:[10.0,10.0], adaptation_rho=0.05:5.0, adaptation_beta=0.1:20.0 with peak |u|
# <= 30 N m. Result: rms e_1 0.00851364 rad, peak |u| 29.3756 N m (bounded True); start (gains_k =
# [10.0, 10.0], gains_a = [1.0, 1.0], adaptation_rho = 0.5, adaptation_beta = 2.0): rms e_1
# 0.0400631 rad, peak |u| 22.1684 N m. Overrides config/paper.yaml: `hyst sim --config FILE`,
# `hyst run --config FILE`.
/controller:
  ros__parameters:
    gains_k: [4.37297, 7.3845]
    gains_a: [9.97886, 0.227535]
    adaptation_rho: 0.093384
    adaptation_beta: 8.02095
