<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS defaults for the biped_walker processes (Fast DDS 2.14, rmw_fastrtps_cpp 8.4, Jazzy).

  biped_sim.ros.environment.setup_environment() points FASTDDS_DEFAULT_PROFILES_FILE at this
  file when the user has not set FASTDDS_DEFAULT_PROFILES_FILE or FASTRTPS_DEFAULT_PROFILES_FILE
  (a user's own profile always wins; FASTDDS_DEFAULT_PROFILES_FILE="" turns this one off).
  RMW_FASTRTPS_USE_QOS_FROM_XML stays unset, so rmw_fastrtps still applies every ROS QoS
  (history, depth, reliability, durability, deadline, lifespan, liveliness) over these
  defaults; what is set here are settings rmw_fastrtps does not touch.

  No transports here on purpose: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps
  turns the built-in transports off and adds its own SHM and UDPv4 descriptors; transports
  declared here would be added beside them.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="biped_walker_participant" is_default_profile="true">
      <rtps>
        <!-- UDP socket buffers of the built-in UDPv4 transport, i.e. with
             ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (with LOCALHOST, also with ROS_STATIC_PEERS,
             rmw_fastrtps's own UDP descriptor keeps the kernel default; on one host the data
             goes over shared memory). Across hosts every message is one datagram: before the
             recorder's bundles (biped_sim/ros/bundle.py, about 5 datagrams a step now) about
             147 per step, 11,000-15,000/s into the recorder at 77-102 steps/s; with the kernel
             default (net.core.rmem_default, 208 KiB) 934-1064 of them per 1000 steps were
             dropped (RcvbufErrors), with these sizes none. Linux silently caps a request at
             net.core.rmem_max / wmem_max (4 MiB on the test machine, read-only inside a
             network namespace, where it shows the host's value) and reports twice what it
             granted: `ss -m` shows rb8388608 for this request and for 16 MiB alike. -->
        <sendSocketBufferSize>4194304</sendSocketBufferSize>
        <listenSocketBufferSize>4194304</listenSocketBufferSize>
        <builtin>
          <discovery_config>
            <!-- Fast DDS 2.14 sends a new participant's first announcement before it
                 registers its receivers (RTPSParticipantImpl::enable), so the immediate
                 reply of a participant that discovers it is lost (seen on the wire: the
                 reply and the heartbeats after it go unanswered); the two then match only
                 at the other's next periodic announcement, 3 s apart by default: 2-3 s
                 stalls in a three-process run. A 0.25 s period bounds that wait (0.1 s
                 measured no better, 0.5 s worse) for a participant that joins later (a
                 foreign reader, a restarted node). In the first second after a participant
                 starts, when the three processes of a run find each other, it announces
                 every 50 ms (Fast DDS's default: 5 at 100 ms). scripts/bench_startup.py,
                 20-step runs with processes, medians of 7, one tree with this profile
                 without and with these lines (two runs): from the simulator up to matched
                 0.22-0.33 s -> 0.14-0.16 s, fixed overhead 1.56-1.86 -> 1.48-1.56 s. -->
            <initialAnnouncements>
              <count>20</count>
              <period>
                <sec>0</sec>
                <nanosec>50000000</nanosec>
              </period>
            </initialAnnouncements>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>250000000</nanosec>
            </leaseAnnouncement>
            <!-- the Fast DDS default, written out: a peer that vanishes without saying so
                 (SIGKILL, a link down) is dropped after this long -->
            <leaseDuration>
              <sec>20</sec>
            </leaseDuration>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="biped_walker_writer" is_default_profile="true">
      <qos>
        <!-- No heartbeat piggybacked on data. A foreign keep_all reader that is slow
             (scripts/bench_foreign.py, slow) fills its history and rejects what follows;
             with piggybacked heartbeats (one every few hundred samples) it NACKs at data
             rate and the writer resends at data rate: measured with a 20 ms-per-callback
             reader beside a one-process 1500-step walk, 5 s of CPU per thread
             (scripts/thread_cpu.py), the walk's
             main thread got 60 % of a core, its send thread (dds.asyn) took 30 % and the
             reader's event thread 53 %; without piggyback 97 %, 2 % and 18 %, and the walk
             rate with that reader went from 55 % to 68.5 % of the rate without one. Lost
             samples are still repaired, at the periodic heartbeat below. -->
        <disable_heartbeat_piggyback>true</disable_heartbeat_piggyback>
      </qos>
      <times>
        <!-- A reliable writer repairs a lost sample, and learns that its readers have
             everything (wait_for_all_acked at the end of a run), at its periodic heartbeat:
             3 s by default, and with piggybacks off only then. Heartbeats are sent only
             while samples are unacknowledged. -->
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
        <!-- NACK suppression after a sample is sent to a reader in another process: Fast DDS's
             default is 0. Fast DDS 2.14 restarts this timer for every sample it sends to such
             a reader (ReaderProxy::from_unsent_to_status). At 0 it fires after every sample:
             the event thread wakes up, walks all of the reader's changes under the writer's
             mutex (convert_status_on_all_changes) and pushes the periodic heartbeat back by a
             full period. Measured with `perf record` beside a slow foreign reader: that thread
             took 12-14 % of a core, and the publishing thread queued on the writer's mutex. At
             50 ms the timer fires only after 50 ms without a send. The periodic heartbeat then
             reaches a remote recorder while the walk runs, and its positive acknowledgements
             keep the writer's per-reader list short. Loss repair waits for a pause, as it did
             at 0, when every sample pushed the heartbeat back.
             Per publish with a slow foreign reader attached, one process: /clock 33.5 ->
             20-25 us, joint_states 39 -> 25-31 us (11-15 us without a reader).
             scripts/bench_foreign.py slow, one process: 80.1 % -> 89.4 % of the rate without
             a reader. A 1000-step run with processes: 89-94 -> 99-108 steps/s. -->
        <nackSupressionDuration>
          <sec>0</sec>
          <nanosec>50000000</nanosec>
        </nackSupressionDuration>
      </times>
    </data_writer>
  </profiles>
</dds>
