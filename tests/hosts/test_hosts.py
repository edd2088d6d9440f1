"""The stack across three hosts (network namespaces joined by a bridge): walks, link faults,
killed peers, packet loss. Run with ``make test-hosts`` (root; not part of ``make test``).

Host a: ``biped-record``; host b: ``biped-controller``; host c: ``biped-sim`` (tests/hosts/stack.py).
Domain ids: 60 (subnet walk), 61 (static-peers walk), 62 (link down 3 s), 63 (link down 15 s),
64 (controller killed), 65 (recorder killed), 66 (packet loss on the controller's link), 67 (on the recorder's); 69 is scripts/bench_hosts.py's.
Faults are timed by the walk's own progress (UDP datagrams received on the recorder's host), and
every fault is checked to have happened mid-walk from the bag's step_summary receive times.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from biped_sim.bag.reader import open_bag

import netns
from stack import (Stack, Walk, assert_complete_bag, last_log_time, run_record, step_log_times)

COMMAND_TIMEOUT = 10.0
EXIT_BOUND = COMMAND_TIMEOUT + 20.0      # s from a fault to the last process's exit
PACED = ("real_time_factor:=5",)         # about 4 steps/s: a walk long enough to hurt mid-way
WALK_DEADLINE = 120.0                    # s for a walk that is expected to finish


def _exit_codes_ok(s: Stack, deadline: float) -> None:
    codes = s.wait_all(deadline)
    assert codes == {"recorder": 0, "controller": 0, "simulator": 0}, \
        f"exit codes {codes}\n{s.report()}"


def _hold(seconds: float, s: Stack) -> None:
    """Keep a fault on for ``seconds`` (the fault's length, not a wait for the graph),
    noting the exit time of any process that ends meanwhile."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        for p in s.procs.values():
            p.poll()
        time.sleep(min(0.02, max(0.0, t_end - time.monotonic())))


def _steps_around(s: Stack, start: str, end: str) -> tuple[int, int, int]:
    """Steps recorded before event ``start``, between ``start`` and ``end``, after ``end``."""
    t0, t1 = s.event(start), s.event(end)
    times = step_log_times(s.bag)
    return (sum(t < t0 for t in times), sum(t0 <= t <= t1 for t in times),
            sum(t > t1 for t in times))


def _output_after(proc, offset: int) -> str:
    return proc.stderr()[offset:]


def _last_line_with(text: str, needle: str) -> str:
    lines = [ln for ln in text.splitlines() if needle in ln.lower()]
    return lines[-1] if lines else ""


# -- the harness itself -------------------------------------------------------------------
def test_network_is_isolated_and_removed():
    """Addresses only inside the host namespaces, the bridge in its own namespace, no default
    route; destroy kills what runs inside and leaves no namespace behind."""
    network = netns.Network.create()
    try:
        root_addrs = netns.sh("ip", "-o", "addr").stdout
        assert network.subnet + "." not in root_addrs, root_addrs
        assert network.name not in netns.sh("ip", "-o", "link").stdout, "a link in the root namespace"
        bridge_addrs = netns.sh("ip", "-n", network.bridge_ns, "-o", "-4", "addr").stdout
        assert network.subnet + "." not in bridge_addrs, bridge_addrs
        for host in network.hosts.values():
            routes = netns.sh("ip", "-n", host.ns, "route").stdout
            assert "default" not in routes, routes
            assert host.ip in netns.sh("ip", "-n", host.ns, "-o", "addr").stdout
        sleeper = subprocess.Popen([*network["a"].exec_prefix(), "sleep", "600"])
        t_end = time.monotonic() + 10
        while sleeper.pid not in netns.namespace_pids(network["a"].ns):
            assert time.monotonic() < t_end, "the process never appeared in the namespace"
            time.sleep(0.01)
    finally:
        network.destroy()
    assert sleeper.wait(timeout=10) == -signal.SIGKILL
    assert network.leftovers() == []


_FLOOD_RECV = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
s.bind(("0.0.0.0", 9999)); s.settimeout(30.0)
print("ready", flush=True)
n = 0
try:
    while True:
        s.recv(100); n += 1
        s.settimeout(1.0)     # after the first datagram: the flood has ended after 1 s of quiet
except socket.timeout:
    pass
print(n)
"""
_FLOOD_SEND = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for i in range(int(sys.argv[2])):
    s.sendto(b"x" * 50, (sys.argv[1], 9999))
    if i % 100 == 0:
        time.sleep(0.001)
"""


def test_loss_filter_drops_about_ten_percent(net):
    """The tc BPF filter drops ~10% of a UDP flood b -> a, and its counter says how many."""
    n = 20000
    send = [*net["b"].exec_prefix(), sys.executable, "-c", _FLOOD_SEND, net["a"].ip]
    subprocess.run(send + ["3"], check=True, timeout=60)     # ARP resolved before the loss
    net.loss("b", 0.10, ("egress",))
    recv = subprocess.Popen([*net["a"].exec_prefix(), sys.executable, "-c", _FLOOD_RECV],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert recv.stdout.readline().strip() == "ready"
        subprocess.run(send + [str(n)], check=True, timeout=60)
        received = int(recv.communicate(timeout=30)[0])
    finally:
        recv.kill()
    dropped = net.dropped("b")
    overflow = netns.udp_counters(net["a"])["RcvbufErrors"]    # the receiver too slow, if any
    lost = (n - received - overflow) / n
    print(f"flood: {n} sent, {received} received, {overflow} receive-buffer overflows, "
          f"{lost:.2%} lost on the link; the filter dropped {dropped}")
    assert 0.08 <= lost <= 0.12, f"{lost:.2%} lost, expected about 10%"
    # the filter's counter matches (it also sees a few IPv6 neighbour packets)
    assert abs(dropped - (n - received - overflow)) <= 20, (dropped, n - received - overflow)


# -- outcome 1: a plain walk ----------------------------------------------------------------
@pytest.mark.parametrize("mode,domain", [("subnet", 60), ("static", 61)])
def test_walk_across_hosts(net, stack, mode, domain):
    """200 steps unpaced: all exit 0, a complete bag, no UDP receive-buffer overflow at the
    recorder, and the messages really crossed the network (UDP, not shared memory). With
    static peers the hosts have no multicast route: unicast discovery alone."""
    steps = 200
    if mode == "static":
        net.remove_multicast_routes()
    s = stack(domain, Walk(steps=steps, mode=mode, command_timeout=COMMAND_TIMEOUT))
    _exit_codes_ok(s, WALK_DEADLINE)
    bag = assert_complete_bag(s.bag, steps)
    udp = s.udp_delta("a")
    messages = sum(t.count for t in bag.topics.values())
    print(f"{mode}: {messages} messages recorded; recorder host UDP {udp}")
    assert udp["RcvbufErrors"] == 0, f"UDP receive buffer overflows at the recorder: {udp}"
    # per step the recorder's host receives at least the simulator's two bundles (one at the
    # heel strike, one at the next step start: biped_sim/ros/bundle.py) and the two commands,
    # each a datagram of its own (on one host they are shared-memory pushes, no datagram)
    assert udp["InDatagrams"] >= 4 * steps, \
        f"only {udp['InDatagrams']} UDP datagrams for {messages} messages in {steps} steps: not over the network?"


# -- outcome 2 and 3: the controller's link goes down ---------------------------------------
def test_link_down_3s_walk_resumes(stack):
    """The controller's link down 3 s mid-walk (< command_timeout): the walk resumes, all exit
    0, nothing lost."""
    steps = 60
    s = stack(62, Walk(steps=steps, params=PACED, command_timeout=COMMAND_TIMEOUT))
    s.wait_walking(16)
    s.mark("down")
    s.net.link("b", up=False)
    assert not s.net.link_is_up("b")
    _hold(3.0, s)
    s.net.link("b", up=True)
    s.mark("up")
    _exit_codes_ok(s, WALK_DEADLINE)
    assert_complete_bag(s.bag, steps)
    before, during, after = _steps_around(s, "down", "up")
    assert before >= 3 and after >= 5, f"not mid-walk: {before} steps before, {after} after"
    assert during <= 1, f"{during} steps walked while the controller was cut off"


def test_link_down_15s_clean_timeout(stack):
    """The controller's link down 15 s (> command_timeout 10 s): the simulator times out
    (exit 1, state timeout), the recorder exits non-zero with a finalized bag saying timeout,
    the controller exits non-zero; all within command_timeout + 20 s of the cut."""
    s = stack(63, Walk(steps=400, params=PACED, command_timeout=COMMAND_TIMEOUT))
    s.wait_walking(16)
    sim_out = len(s["simulator"].stderr())
    s.mark("down")
    t_down = time.monotonic()
    s.net.link("b", up=False)
    _hold(15.0, s)
    s.net.link("b", up=True)
    s.mark("up")
    codes = s.wait_all(EXIT_BOUND - (time.monotonic() - t_down))
    print(f"link down 15 s: {s.exit_times(t_down)} (from the cut)")
    report = s.report()
    assert None not in codes.values(), f"still running {EXIT_BOUND:g} s after the cut: {codes}\n{report}"
    assert codes["simulator"] == 1, f"{codes}\n{report}"
    assert codes["recorder"] != 0 and codes["controller"] != 0, f"{codes}\n{report}"
    bag = open_bag(str(s.bag))
    assert not bag.recovered, f"the bag was not finalized: {bag.recovery_note}"
    run = run_record(bag)
    assert run.get("state") == "timeout", f"run record: {run}"
    assert "controller" in run.get("reason", ""), f"the reason does not name the controller: {run}"
    before = sum(t < s.event("down") for t in step_log_times(s.bag))
    assert before >= 3, f"not mid-walk: {before} steps before the cut"
    line = _last_line_with(_output_after(s["simulator"], sim_out), "timeout")
    assert line, f"the simulator did not log its timeout\n{report}"


# -- outcome 4 and 5: a peer killed with SIGKILL --------------------------------------------
def _kill_mid_walk(stack, domain: int, victim: str, other: str):
    """SIGKILL ``victim`` mid-walk; the simulator must exit 1 with a timeout naming it and
    ``other`` non-zero. Returns the stack and the report."""
    s = stack(domain, Walk(steps=400, params=PACED, command_timeout=COMMAND_TIMEOUT))
    s.wait_walking(16)
    sim_out = len(s["simulator"].stderr())
    s.mark("kill")
    t_kill = time.monotonic()
    s[victim].send_signal(signal.SIGKILL)
    codes = s.wait_all(EXIT_BOUND)
    print(f"{victim} killed: {s.exit_times(t_kill)} (from the kill)")
    report = s.report()
    assert codes[victim] == -signal.SIGKILL, f"{codes}\n{report}"
    assert codes["simulator"] == 1, f"{codes}\n{report}"
    assert codes[other] not in (0, None), f"{codes}\n{report}"
    line = _last_line_with(_output_after(s["simulator"], sim_out), "timeout")
    assert victim in line, f"the simulator's timeout does not name the {victim}: {line!r}\n{report}"
    return s, report


def test_controller_killed(stack):
    """SIGKILL of the controller mid-walk: the simulator exits 1 (timeout, naming the
    controller), the recorder non-zero with a finalized, readable bag."""
    s, report = _kill_mid_walk(stack, 64, "controller", "recorder")
    bag = open_bag(str(s.bag))
    assert not bag.recovered, f"the bag was not finalized: {bag.recovery_note}"
    run = run_record(bag)
    assert run.get("state") == "timeout" and "controller" in run.get("reason", ""), f"run record: {run}"
    before = sum(t < s.event("kill") for t in step_log_times(s.bag))
    assert before >= 3, f"not mid-walk: {before} steps before the kill"


def test_recorder_killed(stack):
    """SIGKILL of the recorder mid-walk: the simulator ends cleanly (exit 1, naming the
    recorder) within command_timeout + 20 s, the controller exits non-zero, and the partial bag
    is readable and holds all but at most ~1 s of the walk."""
    s, report = _kill_mid_walk(stack, 65, "recorder", "controller")
    bag = open_bag(str(s.bag))                  # a bag without a footer is recovered
    lost_s = (s.event("kill") - last_log_time(s.bag)) / 1e9
    n_steps = len(step_log_times(s.bag))
    print(f"recorder killed: {n_steps} steps in the recovered bag ({bag.recovery_note}); "
          f"the last message {lost_s:.2f} s before the kill")
    assert n_steps >= 1, f"no step in the partial bag ({bag.recovery_note})"
    assert lost_s <= 1.5, f"the partial bag ends {lost_s:.2f} s before the kill (~1 s allowed)"


# -- outcome 6: packet loss -----------------------------------------------------------------
@pytest.mark.parametrize("host,domain", [("b", 66), ("a", 67)], ids=["controller", "recorder"])
def test_packet_loss_10_percent(stack, host, domain):
    """10% loss on the controller's link (each direction), or on the recorder's, where the
    simulator's bundles arrive (each a datagram of several IP fragments: losing one loses the
    datagram, repaired from the writer's history), for 10 s mid-walk: all exit 0, nothing
    lost, and the filter really dropped about 10% of that link's packets."""
    steps = 80
    s = stack(domain, Walk(steps=steps, params=PACED, command_timeout=COMMAND_TIMEOUT))
    s.wait_walking(12)
    s.mark("loss")
    s.net.loss(host, 0.10)
    _hold(10.0, s)
    dropped, seen = s.net.dropped(host), s.net.clsact_packets(host)
    s.net.clear_loss(host)
    s.mark("clear")
    print(f"loss: the filter dropped {dropped} of {seen} packets on host {host}'s link")
    _exit_codes_ok(s, WALK_DEADLINE)
    assert_complete_bag(s.bag, steps)
    before, during, after = _steps_around(s, "loss", "clear")
    print(f"loss: steps {before} before, {during} during the 10 s of loss, {after} after")
    assert before >= 1 and after >= 1, f"not mid-walk: {before} steps before, {after} after"
    # about 10% of the link's packets: within 4.5 binomial standard deviations
    assert seen >= 100, f"only {seen} packets crossed host {host}'s link in 10 s"
    assert abs(dropped / seen - 0.10) <= 4.5 * (0.09 / seen) ** 0.5, (dropped, seen)
