#!/usr/bin/env python3
"""metrics.prom read for real: Debian's prometheus-node-exporter (textfile collector) and a
prometheus scraping it, both on 127.0.0.1 with ports chosen free and everything they write in a
temp dir. Two short runs of a tiny config (M = 3):
  - `marla train --workers 1` (marla-learner + one marla-worker); node_exporter's textfile
    directory is the run directory itself; a hand-made ZMTP peer sends one unparsable message,
    so a rejection with reason="parse" must appear;
  - `marla train` in process; a second node_exporter reads a collector directory that holds a
    symlink to the run's metrics.prom (the other recipe of docs/metrics.md).
Through Prometheus's HTTP API (/api/v1/query) each run's series must appear, grow while it
trains, and after a stop (SIGINT, once growth was seen) show marla_run_finished 1 and the
file's final values. promtool lints the file and checks deploy/prometheus/prometheus.yml.
A marla-field team's --metrics file, written into the collector directory, is read the same way.
Exit 77 (ctest: skipped) with a message where the daemons are not installed or cannot start.
Usage: prometheus_test.py SOURCE_DIR BIN_DIR
"""
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request

SRC, BIN = sys.argv[1], sys.argv[2]
SKIP = 77

CONFIG = """name: "prometheus-test"
seed: 3
env { num_processes: 3 sampling_cost: 0.01 horizon: 50 messages: LAST_ACTION agent { } agent { } }
ppo { batch_steps: 1000 rollout_envs: 8 }
runtime { checkpoint_every: 2 keep_checkpoints: 2 validation_episodes: 200 }
"""
# A cap only: each run is stopped once Prometheus has seen it grow.
STEPS_CAP = "3000000"


class Skip(Exception):
    pass


class Fail(Exception):
    pass


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(what, condition, timeout, procs=()):
    """Polls condition() until it returns a true value (returned) or `timeout` s pass (Fail)."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        for name, proc in procs:
            if proc.poll() is not None:
                raise Fail(f"{name} exited ({proc.returncode}) while waiting for {what}")
        if time.monotonic() > deadline:
            raise Fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.2)


def http_get(url):
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read().decode()
    except OSError:
        return None, ""


def tail(path, n=15):
    try:
        with open(path, errors="replace") as f:
            return "".join(f.readlines()[-n:])
    except OSError:
        return "(no log)"


class Prometheus:
    def __init__(self, port):
        self.base = f"http://127.0.0.1:{port}"

    def query(self, expr):
        """The result list of an instant query ([] on any error, so waits just go on)."""
        status, body = http_get(self.base + "/api/v1/query?" + urllib.parse.urlencode({"query": expr}))
        if status != 200:
            return []
        reply = json.loads(body)
        return reply["data"]["result"] if reply.get("status") == "success" else []

    def value(self, expr):
        result = self.query(expr)
        return float(result[0]["value"][1]) if len(result) == 1 else None


def file_values(path):
    """{series: value} of a metrics.prom (the series as written, labels included)."""
    values = {}
    with open(path) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            series, value = line.rsplit(" ", 1)
            values[series] = float(value)
    return values


def send_unparsable_message(port):
    """A ZMTP 3.0 DEALER (NULL mechanism) whose one message is not a WorkerEnvelope."""
    greeting = b"\xff" + b"\x00" * 8 + b"\x7f" + b"\x03\x00" + b"NULL".ljust(20, b"\x00") + b"\x00" + b"\x00" * 31
    prop = b"\x0bSocket-Type" + (6).to_bytes(4, "big") + b"DEALER"
    ready = b"\x05READY" + prop
    body = b"\x0f\x0f\x0f\x0f"  # field 1 with wire type 7: no protobuf parser accepts it
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    # Step by step, as libzmq's own peers do: libzmq fails a handshake whose READY arrives
    # before it has sent its greeting.
    s.sendall(greeting)
    reply = b""
    while len(reply) < 64:
        chunk = s.recv(64 - len(reply))
        if not chunk:
            raise Fail("the learner closed the connection during the ZMTP greeting")
        reply += chunk
    s.sendall(bytes([0x04, len(ready)]) + ready)
    if not s.recv(256).startswith(b"\x04"):  # the learner's READY
        raise Fail("no ZMTP READY from the learner")
    s.sendall(bytes([0x00, len(body)]) + body)
    return s  # kept open until the rejection was seen


def check_run(prom, run, run_dir, driver, args, log, expect, extra=None):
    """Starts `marla train args`, waits until Prometheus sees the run's series grow, stops it
    with SIGINT and waits until Prometheus has the file's final values."""
    sel = f'{{run="{run}"}}'
    with open(log, "w") as out:
        train = subprocess.Popen([os.path.join(BIN, "marla"), "train", "--run-dir", run_dir, "--steps", STEPS_CAP,
                                  "--eval-episodes", "0"] + args, stdout=out, stderr=subprocess.STDOUT)
    procs = [("marla train", train)]
    try:
        wait_for(f"marla_run_info{{driver=\"{driver}\"}} of {run} in Prometheus",
                 lambda: prom.query(f'marla_run_info{{run="{run}",driver="{driver}"}}'), 90, procs)
        first = prom.value(f"marla_agent_steps_total{sel}") or 0.0
        wait_for(f"marla_agent_steps_total of {run} to grow past {first:.0f} and 3 updates",
                 lambda: (prom.value(f"marla_agent_steps_total{sel}") or 0) > first
                 and (prom.value(f"marla_updates_total{sel}") or 0) >= 3, 120, procs)
        wait_for(f"rate(marla_episodes_total) of {run} > 0",
                 lambda: (prom.value(f"rate(marla_episodes_total{sel}[1m])") or 0) > 0, 30, procs)
        if extra:
            extra(procs)
    except Fail as e:
        raise Fail(f"{e}\n--- {log}:\n{tail(log)}")
    finally:
        if train.poll() is None:
            train.send_signal(signal.SIGINT)  # a clean stop: final checkpoint, final metrics.prom
        try:
            rc = train.wait(timeout=90)
        except subprocess.TimeoutExpired:
            train.kill()
            train.wait()
            raise Fail(f"marla train ({run}) did not stop within 90 s of SIGINT:\n{tail(log)}")
    if rc != 0:
        raise Fail(f"marla train ({run}) exited {rc}:\n{tail(log)}")
    wait_for(f"marla_run_finished of {run} == 1", lambda: prom.value(f"marla_run_finished{sel}") == 1, 30)
    final = file_values(os.path.join(run_dir, "metrics.prom"))
    for name in ["marla_agent_steps_total", "marla_updates_total", "marla_episodes_total"]:
        want = final[f"{name}{{run=\"{run}\"}}"]
        wait_for(f"{name} of {run} == {want:.0f} (metrics.prom) in Prometheus",
                 lambda: prom.value(f"{name}{sel}") == want, 30)
    for name in expect:
        if not prom.query(f"{name}{sel}"):
            raise Fail(f"{name}{sel} missing in Prometheus; metrics.prom has: {sorted(final)}")
    lint = subprocess.run(["promtool", "check", "metrics"], input=open(os.path.join(run_dir, "metrics.prom")).read(),
                          capture_output=True, text=True)
    if lint.returncode != 0:
        raise Fail(f"promtool check metrics on {run}: {lint.stdout}{lint.stderr}")
    key = '{run="' + run + '"}'
    print(f"{run} ({driver}): {final['marla_updates_total' + key]:.0f} updates, "
          f"{final['marla_agent_steps_total' + key]:.0f} agent-steps, seen growing in Prometheus")


def check_field(prom, collector, config, tmp):
    """marla-field --metrics written straight into a collector directory (docs/metrics.md, "The
    field"): a team of two fusion agents plays 40 episodes; its series reach Prometheus with the
    file's final values, and promtool accepts the file."""
    path = os.path.join(collector, "team-a.prom")
    log = open(os.path.join(tmp, "field.log"), "w")
    field = subprocess.Popen([os.path.join(BIN, "marla-field"), "--config", config, "--episodes", "40", "--bind",
                              "tcp://127.0.0.1:*", "--metrics", path], stdout=subprocess.PIPE, stderr=log, text=True)
    procs = [field]
    try:
        line = field.stdout.readline()  # "field endpoint tcp://127.0.0.1:PORT", printed once bound
        if not line.startswith("field endpoint "):
            raise Fail(f"marla-field printed {line!r} instead of its endpoint:\n{tail(log.name)}")
        endpoint = line.split()[-1]
        for k in range(2):
            procs.append(subprocess.Popen([os.path.join(BIN, "marla-agent"), "--config", config, "--agent", str(k),
                                           "--field", endpoint, "--policy", "fusion:0.9"],
                                          stdout=log, stderr=subprocess.STDOUT))
        for proc in procs:
            if proc.wait(timeout=120) != 0:
                raise Fail(f"{proc.args[0]} exited with {proc.returncode}:\n{tail(log.name)}")
    except subprocess.TimeoutExpired:
        raise Fail(f"the field's team did not finish 40 episodes in 120 s:\n{tail(log.name)}")
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    lint = subprocess.run(["promtool", "check", "metrics"], input=open(path).read(), capture_output=True, text=True)
    if lint.returncode != 0:
        raise Fail(f"promtool check metrics on the field's file: {lint.stdout}{lint.stderr}")
    written = file_values(path)
    for name in ["marla_field_finished", "marla_field_episodes_total", "marla_field_rounds_total",
                 "marla_field_bayes_risk"]:
        series = f'{name}{{field="team-a"}}'
        if series not in written:
            raise Fail(f"the field's file has no {series}")
        wait_for(f"{series} == {written[series]} in prometheus", lambda: prom.value(series) == written[series], 30)
    episodes = written['marla_field_episodes_total{field="team-a"}']
    if episodes != 40:
        raise Fail(f"the field's file counts {episodes} episodes, not 40")


def check_dashboard(prom, run_dirs):
    """Every query of deploy/prometheus/grafana-dashboard.json is valid PromQL, names only
    series the runs wrote, and the dashboard's run list finds both runs."""
    written = set()
    for d in run_dirs:
        written |= {series.split("{")[0] for series in file_values(os.path.join(d, "metrics.prom"))}
    with open(os.path.join(SRC, "deploy/prometheus/grafana-dashboard.json")) as f:
        dashboard = json.load(f)
    for panel in dashboard["panels"]:
        for target in panel["targets"]:
            expr = target["expr"].replace("$run", ".*")
            for name in re.findall(r"\bmarla_[a-z_]+", expr):
                if name not in written:
                    raise Fail(f"dashboard panel {panel['title']!r} uses {name}, which no metrics.prom has")
            status, body = http_get(prom.base + "/api/v1/query?" + urllib.parse.urlencode({"query": expr}))
            if status != 200 or json.loads(body).get("status") != "success":
                raise Fail(f"dashboard panel {panel['title']!r}: Prometheus refuses {expr!r}: {body[:300]}")
    runs = {r["metric"]["run"] for r in prom.query("marla_run_info")}
    if runs != {"learner-run", "trainer-run"}:
        raise Fail(f"label_values(marla_run_info, run) would list {sorted(runs)}")
    if not prom.query('time() - node_textfile_mtime_seconds{file=~".*[.]prom"}'):
        raise Fail("node_textfile_mtime_seconds has no .prom file: the staleness panel shows nothing")


def main():
    for tool in ["prometheus", "prometheus-node-exporter", "promtool"]:
        if not shutil.which(tool):
            raise Skip(f"{tool} not installed (Debian packages prometheus and prometheus-node-exporter)")
    tmp = tempfile.mkdtemp(prefix="marla-prometheus.")
    daemons = []
    try:
        config = os.path.join(tmp, "config.textproto")
        with open(config, "w") as f:
            f.write(CONFIG)
        learner_run = os.path.join(tmp, "learner-run")
        trainer_run = os.path.join(tmp, "trainer-run")
        collector = os.path.join(tmp, "textfile")
        for d in (learner_run, trainer_run, collector):
            os.makedirs(d)
        # The symlink recipe: the collector directory links to the run's file (which is
        # replaced by rename, so the link always reaches the newest one).
        os.symlink(os.path.join(trainer_run, "metrics.prom"), os.path.join(collector, "trainer-run.prom"))

        check = subprocess.run(["promtool", "check", "config", os.path.join(SRC, "deploy/prometheus/prometheus.yml")],
                               capture_output=True, text=True)
        if check.returncode != 0:
            raise Fail(f"promtool check config deploy/prometheus/prometheus.yml:\n{check.stdout}{check.stderr}")

        exporters = []
        for name, directory in [("exporter-run-dir", learner_run), ("exporter-symlink", collector)]:
            port = free_port()
            log = open(os.path.join(tmp, f"{name}.log"), "w")
            proc = subprocess.Popen(["prometheus-node-exporter", f"--web.listen-address=127.0.0.1:{port}",
                                     "--collector.disable-defaults", "--collector.textfile",
                                     f"--collector.textfile.directory={directory}"],
                                    stdout=log, stderr=subprocess.STDOUT, cwd=tmp)
            daemons.append((name, proc))
            try:
                wait_for(f"{name} on port {port}", lambda: http_get(f"http://127.0.0.1:{port}/metrics")[0] == 200, 20,
                         [(name, proc)])
            except Fail as e:
                raise Skip(f"prometheus-node-exporter does not start here ({e}):\n{tail(log.name)}")
            exporters.append(port)

        prom_port = free_port()
        prom_config = os.path.join(tmp, "prometheus.yml")
        with open(prom_config, "w") as f:
            f.write("global:\n  scrape_interval: 1s\n  scrape_timeout: 1s\nscrape_configs:\n  - job_name: node\n"
                    "    static_configs:\n      - targets: [" + ", ".join(f"'127.0.0.1:{p}'" for p in exporters) +
                    "]\n")
        prom_log = os.path.join(tmp, "prometheus.log")
        prom_proc = subprocess.Popen(["prometheus", f"--config.file={prom_config}",
                                      f"--storage.tsdb.path={os.path.join(tmp, 'tsdb')}",
                                      f"--web.listen-address=127.0.0.1:{prom_port}"],
                                     stdout=open(prom_log, "w"), stderr=subprocess.STDOUT, cwd=tmp)
        daemons.append(("prometheus", prom_proc))
        prom = Prometheus(prom_port)
        try:
            wait_for("prometheus ready", lambda: http_get(prom.base + "/-/ready")[0] == 200, 60,
                     [("prometheus", prom_proc)])
            wait_for("both node exporters up in prometheus",
                     lambda: len([r for r in prom.query('up{job="node"}') if r["value"][1] == "1"]) == 2, 30,
                     [("prometheus", prom_proc)])
        except Fail as e:
            raise Skip(f"prometheus does not start or scrape here ({e}):\n{tail(prom_log)}")

        def reject_one(procs):
            endpoint = wait_for("the learner's endpoint file",
                                lambda: open(os.path.join(learner_run, "endpoint")).read().strip()
                                if os.path.exists(os.path.join(learner_run, "endpoint")) else None, 30, procs)
            peer = send_unparsable_message(int(endpoint.rsplit(":", 1)[1]))
            try:
                wait_for('marla_rejected_messages_total{reason="parse"} >= 1',
                         lambda: (prom.value('marla_rejected_messages_total{run="learner-run",reason="parse"}')
                                  or 0) >= 1, 30, procs)
            finally:
                peer.close()

        check_run(prom, "learner-run", learner_run, "learner", ["--config", config, "--workers", "1"],
                  os.path.join(tmp, "learner-run.log"),
                  ["marla_workers_connected", "marla_accepted_batches_total", "marla_received_bytes_total",
                   "marla_checkpoint_failures_total", "marla_bayes_risk_moving_average", "marla_policy_lag_mean",
                   "marla_ppo_kl", "marla_worker_sessions_joined_total"], reject_one)
        check_run(prom, "trainer-run", trainer_run, "trainer", ["--config", config],
                  os.path.join(tmp, "trainer-run.log"),
                  ["marla_bayes_risk_moving_average", "marla_ppo_entropy", "marla_dropped_updates_total",
                   "marla_validation_bayes_risk", "marla_best_validation_bayes_risk"])
        if prom.query('marla_workers_connected{run="trainer-run"}'):
            raise Fail("the in-process trainer exports marla_workers_connected")
        check_field(prom, collector, config, tmp)
        check_dashboard(prom, [learner_run, trainer_run])
        print("PASSED")
        return 0
    finally:
        for name, proc in reversed(daemons):  # by pid, each one this test started
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Skip as e:
        print(f"SKIPPED: {e}")
        sys.exit(SKIP)
    except Fail as e:
        print(f"FAILED: {e}")
        sys.exit(1)
