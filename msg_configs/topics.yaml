# The topic contract of the biped_walker stack (standard common_interfaces types only).
#
# Units on the wire are SI (REP 103): rad, rad/s, s, N m, N s. The model runs in the paper's
# normalised time t_n = t / T with T = sqrt(leg_length / gravity); the nodes convert at their
# boundary (biped_sim/units.py):
#   time          t   [s]     = t_n * T
#   angular rate  w   [rad/s] = w_n / T
#   hip torque    tau [N m]   = u * foot_mass * gravity * leg_length   (the swing equation of (1)
#                                divided by m l^2, with time scaled by T)
#   heel impulse  P   [N s]   = p / T    (the impact map (3) adds sin(beta) p / (l m_H) to the
#                                normalised rate; dimensionally p = P T)
# Joint order in every JointState below: [stance_leg, swing_leg] = (theta, gamma) of the model:
# the stance leg's and the swing leg's angle to the ground normal, positive when the foot is ahead of
# the hip (+x, the walking direction). Legs swap roles at every heel strike (impact map (2)).
#
# Lockstep protocol (request/reply over topics; replies copy the request's header.stamp):
#   simulator: joint_states (step start, post-impact)  -> controller: hip_torque_cmd
#   simulator: joint_states samples during the swing, /clock, walker_markers
#   simulator: heel_strike (pre-impact state)           -> controller: heel_impulse_cmd
#   simulator: step_summary, then the next step start
# A reply that does not arrive within the simulator's command_timeout ends the run.
#
# QoS (no foreign reader can hurt the walk; the recorder still gets every message):
# every writer is reliable with a keep_last history of `depth` samples. A keep_last writer never
# blocks and never fails a publish because of a reader: when its history is full it drops the
# oldest sample, also one a slow, stalled or dead reader has not acknowledged (that reader then
# loses it, as any `ros2 topic echo` may). The recorder must lose nothing, so it gets explicit
# back-pressure instead (the acknowledgement window): it publishes on _biped/recorder_ack the count it
# has taken of each message stream the simulator sends it (the bundles of _biped/record, and the
# controller's two commands), and a simulator that waits for it (`wait_for: [biped_recorder]`)
# never has more than `depth / 2` messages of one of them published (or, for the controller's
# topics, received) that the recorder has not taken; it pauses the walk until the next
# acknowledgement. Since what the recorder has taken it has received, every sample it has not
# received is still in the writer's history, and reliable delivery repairs any loss from it. A
# recorder that stops acknowledging for command_timeout ends the run (timeout), as a controller
# that stops answering does.
# The recorder gets the simulator's five `bundled: true` topics in bundles on the hidden
# _biped/record (many messages a DDS sample: biped_sim/ros/bundle.py), and stores each message
# under its topic. The controller gets the step starts on _biped/step_start and the heel
# strikes on _biped/heel_strike.
# Foreign readers (relayed: true): the node that publishes such a topic (the simulator; the
# controller for its two commands) publishes it for the stack's own nodes on hidden names (the
# bundles; _biped/<topic> for the controller's commands and the heel strikes), from the walk's
# thread, and the contract's name through the node's relay thread, which takes no GIL, from
# a node (<node>_public: biped_simulator_public, biped_controller_public) and DDS participant of
# its own (biped_sim/ros/relay.py), so a foreign reader that is slow or dies costs that thread,
# not the walk; it gets every message unless a stuck send fills the relay's queue
# (relay.CAPACITY), and then loses the oldest, as from any keep_last writer, except that the
# sample streams (joint_states, /clock, walker_markers) are thinned to the simulator's
# relay_rate (500 a second by default; never a step start). A foreign
# controller publishes its commands on the public names: the simulator and the recorder read
# both names, and a command is identified by its topic and header.stamp, so the public copy of
# a command already taken on the hidden name is dropped (contract.Copies). The recorder's
# acknowledgements have only a hidden name (_biped/recorder_ack): no foreign reader is served by
# the recorder's writer either.
# `depth` is also the depth a keep_last reader of the topic should use. `recorded: false` marks the
# three hidden control topics the recorder does not store as such (its own acknowledgements,
# the bundles, whose messages it stores under their topics, and the step starts again for our
# controller).
topics:
  - topic: joint_states
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 500}
    units: "position rad, velocity rad/s, effort N m (effort[1] = hip torque on the swing leg)"
    relayed: true
    bundled: true
    publisher: biped_simulator
    subscribers: [biped_recorder (in _biped/record), a foreign controller (ours reads _biped/step_start)]
    description: >-
      The walker's joint states at every sample of the global grid t = j / publish_rate (sim
      time) inside a swing, and at every step start (post-impact state, stamp = strike time).
      A step-start message has an empty effort array and the stamp of the heel strike that
      ended the previous step (step 0: stamp 0); swing samples carry effort [0, hip torque].
  - topic: _biped/step_start
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 200}
    units: "position rad, velocity rad/s"
    publisher: biped_simulator
    subscribers: [biped_controller]
    recorded: false
    description: >-
      Hidden, for our controller only: each step-start joint_states message again, the same
      bytes (the bag has it on joint_states). The controller answers step starts only, so it
      no longer receives the swing samples of a step (about 60 of its 62 joint_states at
      50 Hz): measured, that was most of its CPU, and with a slow foreign reader beside a
      --processes walk on two cores it was the walk's rate. A foreign controller reads the
      step starts on joint_states (the messages without effort).
  - topic: _biped/record
    type: std_msgs/msg/UInt8MultiArray
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 256}
    units: "records: uint16 topic index, uint32 length, int64 source time ns, CDR bytes"
    publisher: biped_simulator
    subscribers: [biped_recorder]
    recorded: false
    description: >-
      Hidden, for the recorder only: the simulator's bundled topics (joint_states, /clock,
      heel_strike, step_summary, walker_markers), many messages a bundle
      (biped_sim/ros/bundle.py). The recorder stores each record under its topic, the bytes
      as the public writer publishes them. Across hosts each DDS message is a datagram of its
      own, and the per-message cost was what kept the walk below the one-host rate.
  - topic: /clock
    type: rosgraph_msgs/msg/Clock
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 500}
    units: "s (sim time)"
    relayed: true
    bundled: true
    publisher: biped_simulator
    subscribers: [every node with use_sim_time, biped_recorder (in _biped/record)]
    description: >-
      Sim time, published with every joint_states message and every heel strike. Offered
      reliable so a recorder loses none; rclpy's TimeSource subscribes best-effort, depth 1,
      which a reliable publisher serves.
  - topic: heel_strike
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 200}
    units: "position rad, velocity rad/s, effort N m"
    relayed: true
    hidden_copy: true
    bundled: true
    publisher: biped_simulator
    subscribers: [biped_controller (on _biped/heel_strike), biped_recorder (in _biped/record)]
    description: >-
      Heel-strike event: the pre-impact state (theta-, theta_dot-, gamma-, gamma_dot-) located
      on the guard 2 theta + beta = 0; header.stamp = strike time. The simulator then waits for
      heel_impulse_cmd with the same stamp.
  - topic: hip_torque_cmd
    type: sensor_msgs/msg/JointState
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 200}
    units: "effort N m"
    relayed: true
    hidden_copy: true
    publisher: biped_controller
    subscribers: [biped_simulator, biped_recorder]
    description: >-
      The constant hip torque u of the step (12) (or the measured / exact law), name [hip],
      effort [torque]; header.stamp = the stamp of the step-start joint_states it answers.
  - topic: heel_impulse_cmd
    type: geometry_msgs/msg/Vector3Stamped
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 200}
    units: "vector.x N s (impulse along the trailing leg, towards the hip); y = z = 0"
    relayed: true
    hidden_copy: true
    publisher: biped_controller
    subscribers: [biped_simulator, biped_recorder]
    description: >-
      The heel push-off impulse P of (6) p = a (theta_dot-)^2 + c, header.frame_id
      trailing_leg; header.stamp = the stamp of the heel_strike it answers.
  - topic: step_summary
    type: std_msgs/msg/Float64MultiArray
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 200}
    units: "per field, see layout.dim[0].label"
    relayed: true
    bundled: true
    publisher: biped_simulator
    subscribers: [biped_recorder (in _biped/record)]
    description: >-
      One record per completed step k, fields (SI) named in layout.dim[0].label:
      k, t_start [s], x_k [rad/s], y_k [rad/s], tau_k [s], u_k [N m], P_k [N s],
      theta0 [rad], gamma0 [rad] (u_k, P_k: what the plant applied, noise included), then the
      energetics W_push, E_collision, W_hip, W_gravity [J], step_length [m], speed [m/s], then
      the step's noise ground_slope [rad], push_t [s], push_dv [m/s] (the push's impulse over
      m_H), W_hip_push [J] (0
      without). For cross-checking only: analysis reconstructs the stride map from
      joint_states, heel_strike and the commands.
  - topic: walker_markers
    type: visualization_msgs/msg/MarkerArray
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 500}
    units: "m, in frame world (x forward, z up)"
    relayed: true
    bundled: true
    publisher: biped_simulator
    subscribers: [biped_recorder (in _biped/record), Foxglove 3D panel]
    description: >-
      The walker at marker_rate (sim time): ground, the two legs (one colour each, so the
      swap at heel strike shows), the hip mass, the last footprints.
  - topic: diagnostics
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: {reliability: reliable, durability: transient_local, history: keep_last, depth: 10}
    units: ""
    publisher: biped_simulator, biped_controller
    subscribers: [biped_recorder]
    description: >-
      The run's state (waiting, walking, done, fell, timeout, stopped) with the step, the
      reason of a fall and, at the end, the count of messages published per topic.
  - topic: walker_parameters
    type: rcl_interfaces/msg/ParameterEvent
    qos: {reliability: reliable, durability: transient_local, history: keep_last, depth: 20}
    units: "per parameter, see `ros2 param describe` (the parameter table)"
    publisher: biped_simulator, biped_controller
    subscribers: [biped_recorder]
    description: >-
      The parameters a node actually runs with: new_parameters = every table field it declared,
      once at start-up (stamp 0); changed_parameters = an accepted live update, stamped with the
      sim time of the step start from which it applies. node = the publishing node. The recorder
      stores these (not its own params file) as the bag's biped_walker/parameters record.
  - topic: _biped/recorder_ack
    type: std_msgs/msg/Int64MultiArray
    qos: {reliability: reliable, durability: volatile, history: keep_last, depth: 1}
    units: "messages"
    publisher: biped_recorder
    subscribers: [biped_simulator]
    recorded: false
    description: >-
      Hidden (a `_` token: ros2 topic list leaves it out), so that no foreign reader is served
      by the recorder's writer. The recorder's acknowledgement window: the number of messages
      taken so far per topic
      (topics named in layout.dim[0].label), then closed (1 once the bag is finalized) and
      hearing (1 once the recorder has matched every publisher of every topic it records),
      published after every batch it takes and every 0.5 s while recording. A simulator with
      wait_for [biped_recorder] starts only after an acknowledgement with hearing 1, pauses
      while a topic has depth / 2 messages not acknowledged, and ends the run (timeout) when no
      acknowledgement comes within command_timeout.
