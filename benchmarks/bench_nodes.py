"""Stage timing across processes over DDS: rate, period jitter, model time, latency, flood."""
from __future__ import annotations

import json
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from benchmarks.common import OUT, QUICK, write_table
from benchmarks.procs import Probe, cpu_seconds, rss_kib, start, stop
from piezo_ros.core.bag.reader import recorder_losses
from piezo_ros.nodes.spin import RCLError

WINDOW_S = 2.0 if QUICK else 10.0
PRIORITY = 50  # the stage's default realtime_priority
# the floor's window and the stage's open together this long after the floor says it is
# ready: they opened at its exec, and within its interpreter's start-up (outside its own
# loop) came 14 of a stage's 20 late ticks
FLOOR_MARGIN_S = 0.1
KEEP_ALL = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


def start_floor(rate_hz: float, priority: int) -> subprocess.Popen:
    """The bare sleep loop at this rate and priority, as a process (see open_floor)."""
    return subprocess.Popen([sys.executable, '-m', 'benchmarks.sleep_loop', str(rate_hz),
                             str(priority), str(WINDOW_S)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def open_floor(proc: subprocess.Popen, probe: Probe) -> int:
    """Spin the probe until the floor is ready, then open its window FLOOR_MARGIN_S from
    now; returns that instant [monotonic ns]."""
    probe.spin_until(lambda: bool(select.select([proc.stdout], [], [], 0)[0]), 30.0,
                     'the floor process')
    if proc.stdout.readline().strip() != 'ready':
        raise RuntimeError(f'sleep_loop did not start: {proc.stderr.read().strip()}')
    open_ns = time.monotonic_ns() + round(FLOOR_MARGIN_S * 1e9)
    proc.stdin.write(f'{open_ns}\n')
    proc.stdin.flush()
    return open_ns


def floor_result(proc: subprocess.Popen) -> dict:
    """Fraction of ticks and periods of a sleep loop started by start_floor."""
    out, err = proc.communicate(timeout=WINDOW_S + 30.0)
    if proc.returncode:
        raise RuntimeError(err.strip() or f'sleep_loop exited with {proc.returncode}')
    return json.loads(out)


def _diagnostics(probe: Probe) -> list[dict]:
    diag: list[dict] = []
    probe.node.create_subscription(DiagnosticArray, 'diagnostics', lambda m: diag.extend(
        {kv.key: float(kv.value) for kv in s.values if kv.key != 'scheduling'} | {
            'stamp': m.header.stamp.sec + m.header.stamp.nanosec * 1e-9}
        for s in m.status if s.name == '/piezo_stage'), 10)
    return diag


def stage_timing(rate_hz: float, executor: str, priority: int, *extra: str,
                 topic: str = 'displacement', msg_type=Float64, qos=1000) -> dict:
    """The stage's ticks as seen on `topic` by a probe in another process; extra: more
    stage parameters."""
    proc = start('piezo_ros.nodes.stage', '-p', f'rate_hz:={rate_hz}', '-p',
                 f'executor:={executor}', '-p', f'realtime_priority:={priority}', *extra)
    probe = Probe('timing_probe', message_info=True)
    received: list[tuple[int, int, int, int]] = []  # see Probe.count_arrivals
    try:
        probe.count_arrivals(msg_type, topic, qos, received)
        diag = _diagnostics(probe)
        probe.spin_until(lambda: len(received) > 10 and len(diag) > 0, 30.0, 'the stage')
        floor = start_floor(rate_hz, priority)  # the same window, the same stalls
        open_ns = open_floor(floor, probe)
        time.sleep(max(0.0, (open_ns - time.monotonic_ns()) * 1e-9))
        # the stage's own counts: over the diagnostics messages (1 Hz) from the window's
        # opening on, the floor's start-up left out as from the rest
        first = len(diag)
        # the window on the rmw's clock (source timestamps): what was published in it,
        # however late the probe takes it. WINDOW_S exactly: the probe's spin overran it
        # by up to 40 ms, which counted as more than one message per period (1.004)
        t_start = time.time_ns()
        t_end = t_start + round(WINDOW_S * 1e9)
        cpu0, spun_from = cpu_seconds(proc.pid), time.monotonic()
        probe.spin_for(WINDOW_S)
        cpu = (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - spun_from)
        probe.spin_until(lambda: len(diag) > first + WINDOW_S, 5.0, 'diagnostics')
        window = diag[first:]
    finally:
        probe.close()
        stop(proc)
    inside = np.asarray([r for r in received if t_start <= r[1] < t_end])
    stamps, seq, arrived = inside[:, 1], inside[:, 2], inside[:, 3]
    consecutive = np.diff(seq) == 1  # periods between messages the probe got both of
    periods = np.diff(stamps)[consecutive] * 1e-6
    # clock minus model time when each diagnostics message went out: one period plus the
    # lateness of the tick due then, if model time keeps up; growing, if it drifted
    behind = np.asarray([d['stamp'] - d['model_time_s'] for d in window]) * 1e3
    # the stage's own count of samples over its own clock: no subscriber needed to see it
    own = (window[-1]['samples'] - window[0]['samples']) / (
        (window[-1]['tick_clock_s'] - window[0]['tick_clock_s']) * rate_hz)
    return {'published': int(seq[-1] - seq[0] + 1), 'received': int(seq.size), 'own': own,
            'fraction': (seq[-1] - seq[0] + 1) / (WINDOW_S * rate_hz),
            'p50': np.percentile(periods, 50), 'p99': np.percentile(periods, 99),
            'max': periods.max(),
            'arrival_p99': np.percentile(np.diff(arrived)[consecutive] * 1e-6, 99),
            'late': int(window[-1]['late_ticks'] - window[0]['late_ticks']),
            'span_s': window[-1]['stamp'] - window[0]['stamp'],
            'behind_first': behind[0], 'behind_last': behind[-1], 'behind_max': behind.max(),
            'cpu': cpu, 'floor': floor_result(floor)}


# the in-device servo at its own rate, tracking ramped targets (none come: it holds)
SERVO_20KHZ = ('-p', 'servo:=true', '-p', 'servo_rate_hz:=20000.0', '-p',
               'target_prediction:=ramp')


def real_twin() -> Path:
    """The parameter file piezo_identify gives for the recording the package carries (its
    default model), written with the tables: the twin of a real stage, as `make demo` runs
    it."""
    from piezo_ros.core.identify.data import read_csv
    from piezo_ros.core.identify.models import identify
    from piezo_ros.core.identify.report import params_yaml

    repo = Path(__file__).resolve().parents[1]
    chosen, _ = identify([read_csv(repo / 'test' / 'data' / 'real_stage_train.csv')])
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / 'real_stage_twin.yaml'
    path.write_text(params_yaml([chosen.params], None, ['test/data/real_stage_train.csv']))
    return path


def timing_table() -> None:
    twin = str(real_twin())
    # the same servo on that twin, compensating the identified model
    servo_twin = ('--params-file', twin, *SERVO_20KHZ, '-p', f'compensator_params_file:={twin}')
    cases = [(rate, ex, PRIORITY, (), '') for rate in (1000.0, 2000.0, 5000.0)
             for ex in ('events', 'single')] + [
        (1000.0, 'events', 0, (), ''),
        (1000.0, 'events', PRIORITY, SERVO_20KHZ, ' (servo 20 kHz)'),
        (1000.0, 'events', PRIORITY, servo_twin, " (servo 20 kHz, real stage's twin)")]
    rows = []
    for rate, ex, prio, extra, label in cases:
        r = stage_timing(rate, ex, prio, *extra)
        f = r['floor']
        if extra is servo_twin:
            target = 'information (its identified compensator)'
        elif extra:  # the in-device servo at 20 kHz: ticks as the floor's, within half a core
            met = r['fraction'] >= f['fraction'] - 0.001 and r['cpu'] <= 0.5
            target = ('met' if met else 'MISSED') + ' (servo at 20 kHz: CPU <= 0.5)'
        elif rate != 1000.0:
            target = ''
        elif prio != PRIORITY or ex != 'events':
            target = 'information (not the default configuration)'
        else:  # the default configuration: the targets hold against the same-window floor
            met = (r['fraction'] >= f['fraction'] - 0.001 and r['p99'] <= f['p99'] + 0.1)
            target = 'met' if met else 'MISSED'
        rows.append([f'{rate:g}' + label, ex, _scheduling(prio),
                     target, r['published'],
                     f'{r["fraction"]:.4f}', f'{f["fraction"]:.4f}',
                     f'{r["p50"]:.3f}', f'{r["p99"]:.3f}', f'{f["p99"]:.3f}',
                     f'{r["max"]:.2f}', f'{r["arrival_p99"]:.3f}', r['late'],
                     f'{r["span_s"]:.2f}', f'{r["behind_first"]:.3f}',
                     f'{r["behind_last"]:.3f}', f'{r["behind_max"]:.3f}', f'{r["cpu"]:.2f}'])
    write_table('node_timing', f'Stage timing over DDS, {WINDOW_S:g} s per row',
                ['rate [Hz]', 'executor', 'scheduling', '1 kHz targets', 'published',
                 'fraction of ticks',
                 'floor: fraction', 'period p50 [ms]', 'period p99 [ms]', 'floor: p99 [ms]',
                 'period max [ms]', 'arrival p99 [ms]', 'late ticks (caught up)',
                 'clock span [s]', 'clock - model time: first [ms]', 'last [ms]', 'max [ms]',
                 'stage CPU [cores]'], rows,
                'Published: the span of DDS publication sequence numbers of `displacement` '
                'published within the window (by source timestamp), as seen by a probe in '
                'another process; periods: the '
                'publisher\'s DDS source timestamps of consecutive messages; arrival p99: '
                'the same periods as received by the probe\'s DDS reader (rmw received '
                'timestamps: adds transport jitter). The probe takes serialized messages, all '
                'that are queued at each wake-up. Floor: a bare Python loop sleeping to each '
                'deadline at the same rate and scheduling, in a process of its own, during the '
                'same window: what this machine allowed a periodic Python task meanwhile. '
                'Clock - model time: at each '
                'diagnostics message (1 Hz) over the clock span, the clock minus the model time '
                'it reports; at most one period plus the lateness of the tick due then when '
                'physical time keeps up, growing when it drifts. Targets at 1 kHz, for the '
                'default configuration (events executor, SCHED_FIFO 50 where the host allows '
                'it): a fraction of ticks >= the floor\'s - 0.001 and a period p99 <= the '
                'floor\'s + 0.1 ms; physical time exact; the servo at 20 kHz: the same '
                'fraction, stage CPU <= 0.5 core. The other rows are information; the last: '
                'the same servo on the twin piezo_identify makes of test/data/'
                'real_stage_train.csv, its compensator that model (real_stage_twin.yaml).')


def latency(n: int = 200) -> list:
    proc = start('piezo_ros.nodes.stage', '-p', 'rate_hz:=1000.0')
    probe = Probe('latency_probe', message_info=True)
    state = {'x': 0.0, 'received': 0, 'callback': 0}
    try:
        def on_x(msg: Float64, info: dict) -> None:
            state.update(x=msg.data, received=info['received_timestamp'], callback=time.time_ns())
        probe.node.create_subscription(Float64, 'displacement', on_x, 10)
        pub = probe.node.create_publisher(Float64, 'voltage', 10)
        reset = probe.node.create_client(Trigger, 'piezo_stage/reset')
        probe.spin_until(lambda: reset.service_is_ready() and pub.get_subscription_count(),
                         30.0, 'the stage')
        received, callback = [], []
        for _ in range(n):
            probe.call(reset, Trigger.Request(), 10.0, 'reset')
            probe.spin_until(lambda: state['x'] == 0.0, 5.0, 'rest')
            t0 = time.time_ns()
            pub.publish(Float64(data=50.0))
            probe.spin_until(lambda: state['x'] > 0.0, 5.0, 'a response')
            received.append((state['received'] - t0) * 1e-6)
            callback.append((state['callback'] - t0) * 1e-6)
            pub.publish(Float64(data=0.0))
    finally:
        probe.close()
        stop(proc)
    r, c = np.asarray(received), np.asarray(callback)
    return [n, f'{np.percentile(r, 50):.3f}', f'{np.percentile(r, 99):.3f}', f'{r.max():.2f}',
            f'{np.percentile(c, 50):.3f}', f'{np.percentile(c, 99):.3f}']


def flood(priority: int, rate_hz: float = 10_000.0) -> list:
    """10 kHz voltage commands into the 1 kHz stage for WINDOW_S while everything is recorded."""
    with tempfile.TemporaryDirectory(prefix='piezo_bench_') as tmp:
        return _flood(priority, rate_hz, Path(tmp) / 'flood')


def _flood(priority: int, rate_hz: float, bag: Path) -> list:
    stage = start('piezo_ros.nodes.stage', '-p', f'realtime_priority:={priority}')
    recorder = start('piezo_ros.nodes.recorder', '-p', f'output:={bag}', '-p', 'all_topics:=true')
    probe = Probe('flooder')
    try:
        diag = _diagnostics(probe)
        pub = probe.node.create_publisher(Float64, 'voltage', KEEP_ALL)
        probe.spin_until(lambda: pub.get_subscription_count() >= 2 and len(diag) > 1, 30.0,
                         'stage and recorder')
        probe.spin_for(1.0)  # the recorder subscribes to the stage's topics as it finds them
        first, rss0 = dict(diag[-1]), rss_kib(stage.pid)
        n, batch, t0 = int(rate_hz * WINDOW_S), 10, time.perf_counter()
        refused = 0
        for i in range(0, n, batch):
            for j in range(i, i + batch):
                msg = Float64(data=50.0 + 40.0 * np.sin(j * 1e-3))
                while True:  # a KEEP_ALL writer whose readers stall refuses after 100 ms
                    try:
                        pub.publish(msg)
                        break
                    except RCLError:
                        refused += 1
                        probe.executor.spin_once(timeout_sec=0.001)
            probe.executor.spin_once(timeout_sec=0)
            time.sleep(max(0.0, t0 + (i + batch) / rate_hz - time.perf_counter()))
        pub.wait_for_all_acked()
        count = len(diag)
        probe.spin_until(lambda: len(diag) > count + 1, 5.0, 'diagnostics after the flood')
        last, rss1 = diag[-1], rss_kib(stage.pid)
    finally:
        probe.close()
        stop(stage)
        stop(recorder)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    recorded = {t['topic_metadata']['name']: t['message_count']
                for t in meta['topics_with_message_count']}
    lost = recorder_losses(bag)
    span = last['stamp'] - first['stamp']
    return [_scheduling(priority), f'{(last["ticks"] - first["ticks"]) / (span * 1000.0):.4f}',
            int(last['late_ticks'] - first['late_ticks']),
            f'{(first["stamp"] - first["model_time_s"]) * 1e3:.3f}',
            f'{(last["stamp"] - last["model_time_s"]) * 1e3:.3f}',
            n, recorded.get('/voltage', 0), refused, f'{(rss1 - rss0) / 1024:+.1f}',
            ', '.join(f'{t}: {k}' for t, k in sorted(lost.items()) if k) or 'none',
            recorder.returncode]


def joints_table() -> None:
    """One joint_states message per tick for 1, 100 and 1000 joints at 1 kHz, and 5 kHz
    with joint_states alone against the three Float64 topics of one joint."""
    rows = []
    cases = [(1000.0, n, ['joint_states']) for n in (1, 100, 1000)] + [
        (5000.0, 1, ['joint_states']), (5000.0, 1, ['displacement', 'hysteresis',
                                                    'applied_voltage'])]
    for rate, joints, outputs in cases:
        names = '[' + ', '.join(f"'j{i}'" for i in range(joints)) + ']'
        topic, msg_type = (('joint_states', JointState) if outputs == ['joint_states']
                           else ('displacement', Float64))
        r = stage_timing(rate, 'events', PRIORITY, '-p', f'joint_names:={names}', '-p',
                         f'outputs:=[{", ".join(outputs)}]', topic=topic, msg_type=msg_type)
        f = r['floor']
        rows.append([f'{rate:g}', joints, ' + '.join(outputs), r['published'],
                     f'{r["fraction"]:.4f}', f'{r["own"]:.4f}', f'{f["fraction"]:.4f}',
                     f'{r["fraction"] - f["fraction"]:+.4f}', f'{r["p99"]:.3f}',
                     f'{f["p99"]:.3f}', r['received'], f'{r["cpu"]:.2f}'])
    write_table('joints', f'Many joints, one stamped message per tick ({WINDOW_S:g} s per row)',
                ['rate [Hz]', 'joints', 'published per tick', 'published', 'fraction of ticks',
                 'by its own count', 'floor: fraction', 'stage - floor', 'period p99 [ms]',
                 'floor: p99 [ms]', 'received by a client in another process',
                 'stage CPU [cores]'], rows,
                'As the timing table, measured on the first topic named (joint_states, or '
                'displacement for the three Float64 topics); by its own count: the samples the '
                'stage reports in diagnostics over the clock span of its ticks (what it does '
                'while the probe takes a core). Targets: 1000 joints at 1 kHz '
                'within 0.5 % of the floor; 5 kHz with joint_states only within 1 % of the '
                'floor; the client receives what was published.')


def _scheduling(priority: int) -> str:
    return f'FIFO {priority}' if priority else 'normal'


def main() -> None:
    timing_table()
    joints_table()
    write_table('latency', 'Voltage command to first displacement reflecting it (1 kHz)',
                ['probes', 'p50 [ms]', 'p99 [ms]', 'max [ms]', 'callback p50 [ms]',
                 'callback p99 [ms]'], [latency()],
                'From just before the probe publishes a voltage to the DDS reception time '
                '(rmw received timestamp) of the first displacement that moved; callback: to '
                'the probe\'s callback instead. The stage applies a command at its arrival '
                'instant, so the next tick shows it: up to one period, plus transport both ways. '
                'Target p99 <= 2 ms.')
    write_table('flood', f'10 kHz voltage commands for {WINDOW_S:g} s into the 1 kHz stage, '
                'everything recorded',
                ['stage scheduling', 'fraction of ticks', 'late ticks (caught up)',
                 'clock - model time: before [ms]', 'after [ms]', 'commands sent',
                 'commands recorded', 'publishes refused, then retried',
                 'stage memory growth [MiB]', 'recorder: counted never received',
                 'recorder exit status'],
                [flood(PRIORITY), flood(0)],
                'Stage, recorder (all topics) and the flooding publisher are three processes on '
                'this machine. Fraction of ticks: the stage\'s own tick count over clock time. '
                'The flooding publisher is KEEP_ALL: when a reader stalls for 100 ms, Fast DDS '
                'refuses a publish; the same command is then sent again after a 1 ms spin. '
                'Counted never received: what the stage\'s KEEP_LAST outputs overwrote while '
                'the recorder was behind, by the gaps in their sequence numbers (exit status '
                '1 then). Target (issue 6): >= 0.99 of ticks, no loss, flat memory.')


if __name__ == '__main__':
    main()
