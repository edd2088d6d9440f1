# (12) used as printed, from the measured start state, on the linear plant: the
# return map has a multiplier -17.17 and the walker falls at step 13 from round-off.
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
    torque_law: paper
    x0: -0.21
    steps: 50
    publish_rate: 50.0
    marker_rate: 10.0
