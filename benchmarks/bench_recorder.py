"""Recorder throughput: highest loss-free rate on one and four topics, size on disk, CPU."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from benchmarks.common import write_table
from benchmarks.procs import Probe, cpu_seconds
from piezo_ros.cli.processes import child_env
from piezo_ros.nodes.rclpy_compat import RCLError

KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
SECONDS = 3.0


def run(rate_hz: float, n_topics: int) -> dict:
    with tempfile.TemporaryDirectory(prefix='piezo_bench_') as tmp:
        return _run(rate_hz, n_topics, Path(tmp) / 'bag')


def _run(rate_hz: float, n_topics: int, bag: Path) -> dict:
    topics = [f'bench_{i}' for i in range(n_topics)]
    proc = subprocess.Popen([sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args',
                             '-p', f'output:={bag}', '-p', f'topics:=[{",".join(topics)}]'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=child_env())
    probe = Probe('recorder_bench')
    try:
        pubs = [probe.node.create_publisher(Float64, t, KEEP_ALL) for t in topics]
        probe.spin_until(lambda: all(p.get_subscription_count() for p in pubs), 30.0,
                         'the recorder')
        probe.spin_for(0.5)  # the recorder subscribes after discovering the publishers
        n = int(rate_hz * SECONDS)
        cpu0, start = cpu_seconds(proc.pid), time.perf_counter()
        blocked = False
        for i in range(n):
            while time.perf_counter() - start < i / rate_hz:
                pass
            try:
                pubs[i % n_topics].publish(Float64(data=float(i)))
            except RCLError:  # KEEP_ALL history full: the recorder fell behind
                blocked, n = True, i
                break
        achieved = n / (time.perf_counter() - start)
        for p in pubs:
            p.wait_for_all_acked()
        cpu = (cpu_seconds(proc.pid) - cpu0) / (time.perf_counter() - start)
    finally:
        probe.close()
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    recorded = sum(int(c) for c in re.findall(r'/bench_\d+: (\d+)', out))
    size = sum(f.stat().st_size for f in bag.glob('*.mcap'))
    return {'sent': n, 'recorded': recorded, 'achieved': achieved, 'cpu': cpu,
            'bytes': size / max(recorded, 1), 'blocked': blocked}


def crash_window(rate_hz: float, flush_interval_s: float = 0.5) -> list:
    """A SIGKILL while the publisher asks more than the recorder writes: how much of the
    last data is lost, against flush_interval_s."""
    with tempfile.TemporaryDirectory(prefix='piezo_crash_') as tmp:
        return _crash_window(rate_hz, flush_interval_s, Path(tmp))


def _last_log_time_s(bag: Path, topic: str) -> float:
    """The recorder's reception time (its log time, system clock) of topic's last message."""
    from mcap.reader import make_reader

    last = 0
    for path in bag.glob('*.mcap'):
        with open(path, 'rb') as f:
            for _, channel, message in make_reader(f).iter_messages():
                if channel.topic == topic:
                    last = max(last, message.log_time)
    return last * 1e-9


def _crash_window(rate_hz: float, flush_interval_s: float, tmp: Path) -> list:
    from piezo_ros.core.bag import recover_bag
    proc = subprocess.Popen([sys.executable, '-m', 'piezo_ros.nodes.recorder', '--ros-args',
                             '-p', f'output:={tmp / "bag"}', '-p', 'topics:=[crash]',
                             '-p', f'flush_interval_s:={flush_interval_s}'],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=child_env())
    probe = Probe('crash_bench')
    sent: list[float] = []
    try:
        pub = probe.node.create_publisher(Float64, 'crash', KEEP_ALL)
        probe.spin_until(lambda: pub.get_subscription_count() > 0, 30.0, 'the recorder')
        probe.spin_for(0.5)
        start = time.perf_counter()
        while (now := time.perf_counter()) - start < SECONDS:
            while len(sent) < (now - start) * rate_hz:  # never past the end, however slow
                try:
                    pub.publish(Float64(data=float(len(sent))))
                except RCLError:  # back-pressure from the recorder: try again
                    break
                sent.append(time.perf_counter())
        killed, killed_wall = time.perf_counter(), time.time()
        proc.kill()
        proc.wait()
    finally:
        probe.close()
    kept = recover_bag(tmp / 'bag', tmp / 'recovered').counts.get('/crash', 0)
    from_sending = killed - sent[kept] if kept < len(sent) else 0.0
    # what the recorder had taken and the kill lost came in after the last message kept
    received = _last_log_time_s(tmp / 'recovered', '/crash') if kept else killed_wall
    window = killed_wall - received if kept < len(sent) else 0.0
    # how long the last message kept waited in the publisher's history and in DDS
    waited = received - (sent[kept - 1] + killed_wall - killed) if kept else float('nan')
    return [f'{rate_hz:g}', f'{len(sent) / SECONDS:.0f}', len(sent), kept, len(sent) - kept,
            f'{window:.3f}', f'{flush_interval_s:g}',
            'yes' if window <= flush_interval_s + 0.1 else 'NO', f'{waited:.3f}',
            f'{from_sending:.3f}']


def main() -> None:
    write_table('crash_window', 'Recorder crash window: SIGKILL after 3 s of a load the '
                'recorder cannot keep up with',
                ['asked [msg/s]', 'sent [msg/s]', 'sent', 'recovered', 'lost',
                 'lost window, from reception [s]', 'flush_interval_s',
                 'within flush_interval_s + 0.1 s', 'last kept: waited before reception [s]',
                 'lost window, from sending [s]'],
                [crash_window(rate) for rate in (20_000.0, 60_000.0)],
                'Lost window from reception: from the recorder\'s reception (its log time) of '
                'the last message in the recovered bag to the kill; whatever the recorder had '
                'taken and the kill lost came in within it. The recorder flushes by age during '
                'a backlog and holds the executor back when the writer falls behind. Waited: '
                'how long that last message sat in the publisher\'s history and in DDS before '
                'the recorder took it (its readers keep all, at most 1000 messages each waiting '
                'in DDS, nodes/recorder_fastdds.xml; the KEEP_ALL publisher is held back); '
                'what still sat there at the kill is lost with the publisher, not the '
                'recorder. From sending: from the sending of the first message missing to the '
                'kill, both together (information). Target: lost window from reception <= '
                'flush_interval_s + 0.1 s at 60 000 msg/s asked.')
    rows = []
    for n_topics in (1, 4):
        best = None
        for rate in (5_000.0, 10_000.0, 20_000.0, 40_000.0):
            r = run(rate, n_topics)
            lossless = r['recorded'] == r['sent'] and not r['blocked']
            verdict = 'yes' if lossless else ('publisher blocked' if r['blocked'] else 'NO')
            rows.append([n_topics, f'{rate:g}', f'{r["achieved"]:.0f}', r['sent'], r['recorded'],
                         verdict, f'{r["bytes"]:.1f}', f'{r["cpu"]:.2f}',
                         f'{r["recorded"] / max(r["sent"], 1):.4f}'])
            if lossless:
                best = rate
            else:
                break
        print(f'{n_topics} topic(s): highest loss-free rate tried {best}')
    write_table('recorder', f'Recorder throughput ({SECONDS:g} s per row, std_msgs/Float64)',
                ['topics', 'asked [msg/s]', 'sent [msg/s]', 'sent', 'recorded', 'no loss',
                 'bytes/message on disk (zstd)', 'recorder CPU [cores]', 'recorded / sent'],
                rows, 'Publisher: KEEP_ALL reliable, in the benchmark process; the recorder '
                'is a separate process stopped by SIGINT. Rates go up until one loses.')


if __name__ == '__main__':
    main()
