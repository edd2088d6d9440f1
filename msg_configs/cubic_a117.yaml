# The cubic plant (25) at a = 117 (the paper's Figs 11-12) under the exact law.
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
    plant: cubic
    torque_law: exact
    x0: -0.21
    steps: 300
    publish_rate: 50.0
    marker_rate: 10.0
