# The paper's period-2 scenario, a = 120 > a1 (Figs 9-10). What really happens: x03 =
# -0.19501 > -x_crit, the stance leg cannot pass midstance; the exact-law walk falls at step 161.
# Standard ROS 2 params file: keys are fields of biped_sim.model.params.WalkerParams and
# RunSettings (units and ranges there). Use: biped-walk run --params-file <this file>
/**:
  ros__parameters:
    hip_mass: 10.0
    foot_mass: 1.0
    leg_length: 1.0
    gravity: 9.8
    strike_angle: 0.4
    impulse_gain_a: 120.0
    impulse_offset_c: -5.5
    plant: linear
    torque_law: exact
    x0: -0.21
    steps: 300
    publish_rate: 50.0
    marker_rate: 10.0
