# The paper's section-4 period-1 scenario (a = 117 < a1 = 119.7092), standard ROS 2 params file.
# Keys are the fields of biped_sim.params.WalkerParams (units and ranges there).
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
