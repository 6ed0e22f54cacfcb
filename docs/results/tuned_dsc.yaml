# Controller tuned by `hyst tune --config docs/results/dsc.yaml --out docs/results/tuned_dsc.yaml
# --no-progress`: differential evolution (seed 0, popsize 10, maxiter 60; 60 generations, 3663
# runs of 20 s) over gains_k=[2.0,2.0]:[40.0,40.0], gains_a=[0.1,0.1]:[10.0,10.0],
# adaptation_rho=0.05:5.0, adaptation_beta=0.1:20.0 with peak |u| <= 30 N m. Result: rms e_1
# 0.0032506 rad, peak |u| 28.2788 N m (bounded True); start (gains_k = [10.0, 10.0], gains_a =
# [1.0, 1.0], adaptation_rho = 0.5, adaptation_beta = 2.0): rms e_1 0.0471364 rad, peak |u|
# 22.1688 N m. Overrides config/paper.yaml (with the sections of dsc.yaml): `hyst sim --config
# FILE`, `hyst run --config FILE`.
/controller:
  ros__parameters:
    method: dsc
    gains_k: [2.40439, 19.8237]
    gains_a: [0.437146, 0.122969]
    adaptation_rho: 0.0703204
    adaptation_beta: 14.7609
