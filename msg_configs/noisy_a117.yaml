# The paper's period-1 gait (a = 117, linear plant, exact law) started on its fixed point
# x01 = -0.2083247 (14), with push-off noise: the plant applies p_k + 0.03 xi_k (7 % of
# |p01| = 0.4223; the controller commands the noiseless p_k). Seed 4: the walk falls at step
# 101 (biped-walk simulate with these values agrees); the mean first-passage time at this
# noise is 103.5 steps (biped-walk mfpt --law exact --noise-impulse 0.03 --walks 4000 --seed 1).
# Standard ROS 2 params file: keys are fields of biped_sim.model.params.WalkerParams and
# RunSettings (units and ranges there). Use: biped-walk run --params-file <this file>
/**:
  ros__parameters:
    hip_mass: 10.0
    foot_mass: 1.0
    leg_length: 1.0
    gravity: 9.8
    strike_angle: 0.4
    impulse_gain_a: 117.0
    impulse_offset_c: -5.5
    plant: linear
    torque_law: exact
    x0: -0.2083247156166392
    noise_impulse: 0.03
    noise_seed: 4
    steps: 300
    publish_rate: 50.0
    marker_rate: 10.0
