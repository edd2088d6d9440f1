# The paper's section-4 period-1 scenario (a = 117 < a1 = 119.7092) on the linear plant (7).
# torque_law exact: on the nominal gait it equals (12), and it keeps the walker on the gait
# when the start of each step is measured (the paper's (12) as printed falls at step 13 from
# round-off: see paper_law_linear.yaml and the README).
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
    x0: -0.21
    steps: 300
    publish_rate: 50.0
    marker_rate: 10.0
