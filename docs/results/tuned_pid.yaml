# Controller tuned by `hyst tune --config docs/results/pid.yaml --out docs/results/tuned_pid.yaml
# --no-progress`: differential evolution (seed 0, popsize 10, maxiter 60; 40 generations, 1233
# runs of 20 s) over pid_kp=0.0:500.0, pid_ki=0.0:5000.0, pid_kd=0.0:100.0 with peak |u| <= 30 N
# m. Result: rms e_1 0.000678346 rad, peak |u| 29.7091 N m (bounded True); start (pid_kp = 18.0,
# pid_ki = 40.0, pid_kd = 2.5): rms e_1 0.0278913 rad, peak |u| 23.9721 N m. Overrides
# config/paper.yaml (with the sections of pid.yaml): `hyst sim --config FILE`, `hyst run --config
# FILE`.
/**/controller:
  ros__parameters:
    method: pid
    pid_kp: 215.907
    pid_ki: 4263.08
    pid_kd: 99.8563
