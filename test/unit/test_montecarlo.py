"""hfv-montecarlo: the vectorised campaign core, its draws, determinism and backends."""
import io
import json
import math
import shlex

import numpy as np
import pytest

from hfv_control.tools import sim as cli
from hfv_control.tools import montecarlo
from hfv_control.sim.montecarlo import RANGED, Campaign, local_cluster, progress_bar, run_campaign
from hfv_control.core.specs import SCHEMA
from hfv_control.sim.offline import PER_RUN_KEYS, simulate, simulate_batch
from hfv_plant.plant import BatchPlant, build_plant
from hfv_plant.model import inertia_draw
from hfv_plant.schema import ParameterError

#: The variations every scenario can take (the actuator and sensor ones need a servo or noise to vary).
ALL = tuple(v for v in montecarlo.VARIATIONS if v not in RANGED)


def run_params(c: Campaign, law: str):
    base = c.base_params(law)
    return [SCHEMA.resolve(c.overrides(i), base=base) for i in range(c.runs)]


def strip(res):
    res = dict(res)
    for k in ("elapsed_s", "backend", "workers", "scheduler"):
        res.pop(k)
    return res


@pytest.mark.parametrize("law", ["hybrid", "adaptive", "indi_observer", "paper_literal"])
def test_vectorised_equals_sequential(law):
    """One batch of N runs (per-run inertia, mu, phase, scale) == N single simulate() runs, to 1e-9 rad."""
    c = Campaign(laws=(law,), runs=5, seed=11, vary=ALL, sets=("duration_s=1.5",))
    ps = run_params(c, law)
    batch = simulate_batch(ps)
    assert len({round(float(q), 12) for q in batch.iy_ratio}) == 5
    for i, p in enumerate(ps):
        single = simulate(p)
        assert np.max(np.abs(batch.x[:, i] - single.x)) <= 1e-9
        assert np.max(np.abs(batch.u[:, i] - single.u)) <= 1e-9
        rebuilt = batch.run(i)
        for f in ("x", "u", "d", "dhat", "theta2", "y"):
            assert np.max(np.abs(getattr(rebuilt, f) - getattr(single, f))) <= 1e-9, f
        assert rebuilt.iy_ratio == single.iy_ratio
        assert rebuilt.score()["channels"]["theta"]["ts_s"] == single.score()["channels"]["theta"]["ts_s"]
    theta = simulate_batch(ps, record="theta")  # theta's metrics streamed as it flies, nothing kept per step
    assert theta.x is None
    for i in range(len(ps)):
        assert theta.theta_metrics(i).as_dict() == batch.run(i).score()["channels"]["theta"]


def test_a_run_in_a_batch_is_its_flight_alone_bit_for_bit():
    """The one-run loop reuses one scratch row for every run of a batch, the threaded loop has a row
    a run: nothing of one run may reach the next. The runs differ in what sizes the scratch (the
    actuator's delay line, longest first) and in their noise, inertia and phase."""
    q = SCHEMA.resolve({"model.actuator": "custom", "duration_s": 0.5, "sensor.delay_steps": 2,
                        "sensor.noise_std": 1e-3, "elevator_bandwidth_rad_s": 60.0})
    ps = [SCHEMA.resolve(o, base=q) for o in (
        {"elevator_delay_steps": 4, "seed": 1, "delta_iy": 0.2, "disturbance.phase_rad": [0.3, 0.0, 1.0]},
        {"elevator_delay_steps": 0, "seed": 2, "delta_iy": 0.1},
        {"elevator_delay_steps": 2, "seed": 3, "delta_mu_deg": 1.0})]
    full = simulate_batch(ps)
    for i, p in enumerate(ps):
        alone = simulate(p)
        for f in ("x", "u", "dhat", "x_meas", "theta2"):
            assert np.array_equal(getattr(full, f)[:, i], getattr(alone, f)), (i, f)
    serial, threaded = simulate_batch(ps, record="theta"), simulate_batch(ps, record="theta", parallel=True)
    assert np.array_equal(serial.theta_results, full.theta_results, equal_nan=True)
    assert np.array_equal(threaded.theta_results, full.theta_results, equal_nan=True)
    assert len({float(v) for v in full.theta_results[:, 5]}) == 3  # three different flights


def test_the_one_run_loop_sets_every_state_of_its_scratch_and_checks_its_length():
    """At the kernels: scratch rows full of NaN or 1e300 fly the numbers a fresh row does, run by
    run, with per-run sensor delays too (which the parameters cannot vary within a batch), in
    the AOT and the JIT build and over threads; a row shorter than a run needs is refused."""
    from hfv_kernels import K, step
    q = SCHEMA.resolve({"model.actuator": "custom", "duration_s": 0.3, "sensor.delay_steps": 1,
                        "sensor.noise_std": 1e-3, "elevator_bandwidth_rad_s": 60.0})
    ps = [SCHEMA.resolve(dict(o, seed=i), base=q) for i, o in enumerate(
        ({"elevator_delay_steps": 4}, {"elevator_delay_steps": 0}, {"elevator_delay_steps": 2}))]
    batch = packed(ps)
    batch.runs[:, K.RUN_SENS + K.N_DELAY], batch.runs[:, K.RUN_SENS + K.N_QDELAY] = (5, 0, 1), (3, 0, 4)
    size = K.work_size(batch.runs, batch.law)
    # the longest actuator (4 periods) and the longest sensor history, that of run 0
    assert size == step.W_FIXED + (step.S_FIFO + 4) + (step.S_FIFO + 0) + (step.N_HIST + 3 * 6 + 3 + 1)
    none = np.empty((1, 0, K.REC_SIZE))

    def alone(i):
        one = batch._replace(plants=batch.plants[i:i + 1], runs=batch.runs[i:i + 1], keys=batch.keys[i:i + 1])
        res = np.empty((1, K.RESULT_SIZE))
        step.fly_serial(*one, none, res, np.zeros((1, K.work_size(one.runs, one.law))))
        return res[0]
    expected = np.array([alone(i) for i in range(3)])
    assert len({float(v) for v in expected[:, 5]}) == 3
    for fly in (K.fly_serial, step.fly_serial):
        for fill in (np.nan, 1e300):
            res = np.empty((3, K.RESULT_SIZE))
            fly(*batch, none, res, np.full((1, size), fill))
            assert np.array_equal(res, expected, equal_nan=True), (fly, fill)
    res = np.empty((3, K.RESULT_SIZE))
    step.fly_parallel(*batch, res, np.full((3, size), np.nan))
    assert np.array_equal(res, expected, equal_nan=True)
    for fly in (K.fly_serial, step.fly_serial):
        with pytest.raises(ValueError, match="scratch row is shorter"):
            fly(*batch, none, np.empty((3, K.RESULT_SIZE)), np.zeros((1, size - 1)))
    with pytest.raises(ValueError, match="a scratch row per run"):
        step.fly_parallel(*batch, np.empty((3, K.RESULT_SIZE)), np.zeros((2, size)))


def packed(ps):
    """The arrays simulate_batch(ps) hands the one-run loop (hfv_control.sim.flight.Packed)."""
    from hfv_kernels import K
    from hfv_control.sim.flight import Packed
    got = {}
    saved = K.fly_serial
    K.fly_serial = lambda *a: got.setdefault("args", a)
    try:
        simulate_batch(ps, record="theta")
    finally:
        K.fly_serial = saved
    return Packed(*got["args"][:len(Packed._fields)])


def test_the_loops_refuse_arrays_shorter_than_their_layouts():
    """Nothing in a flight is bounds-checked: every packed array's length is, before it is read."""
    from hfv_kernels import K, step
    batch = packed([SCHEMA.resolve({"duration_s": 0.01, "seed": s}) for s in (1, 2)])
    size = K.work_size(batch.runs, batch.law)
    res, work, none = np.empty((2, K.RESULT_SIZE)), np.empty((1, size)), np.empty((1, 0, K.REC_SIZE))
    short = {"flight": batch.flight[:-1], "plants": np.ascontiguousarray(batch.plants[:, :-1]),
             "runs": np.ascontiguousarray(batch.runs[:, :-1]), "law": batch.law[:-1]}
    for fly in (K.fly_serial, step.fly_serial):
        for name, a in short.items():
            with pytest.raises(ValueError, match="shorter than its layout"):
                fly(*batch._replace(**{name: a}), none, res, work)
        with pytest.raises(ValueError, match="a row per run"):
            fly(*batch._replace(keys=batch.keys[:1]), none, res, work)
        with pytest.raises(ValueError, match="a record per run"):
            fly(*batch, np.empty((1, 2, K.REC_SIZE)), res, work)
        steps = int(batch.flight[K.F_N]) + 1
        with pytest.raises(ValueError, match=r"n \+ 1 rows of REC_SIZE"):
            fly(*batch, np.empty((2, steps - 1, K.REC_SIZE)), res, work)
        with pytest.raises(ValueError, match=r"n \+ 1 rows of REC_SIZE"):
            fly(*batch, np.empty((2, steps, K.REC_SIZE - 1)), res, work)
        fly(*batch, none, res, work)
        recorded = np.empty((2, K.RESULT_SIZE))
        fly(*batch, np.empty((2, steps, K.REC_SIZE)), recorded, work)  # the lengths they need are enough
        assert np.array_equal(recorded, res, equal_nan=True)
    with pytest.raises(ValueError, match="a row per run"):
        step.fly_parallel(*batch._replace(plants=batch.plants[:1]), res, np.empty((2, size)))
    with pytest.raises(ValueError, match="shorter than its layout"):
        K.work_size(batch.runs[:, :-1], batch.law)


def test_batch_rejects_runs_that_differ_in_shared_parameters():
    c = Campaign(laws=("hybrid",), runs=2, sets=("duration_s=0.1",))
    ps = run_params(c, "hybrid")
    ps[1] = SCHEMA.resolve({"cascade.w_q": 25.0}, base=ps[1])
    with pytest.raises(ValueError, match="cascade.w_q"):
        simulate_batch(ps)
    assert "seed" in PER_RUN_KEYS


def test_draws_follow_the_seed_and_match_hfv_sim():
    c = Campaign(laws=("hybrid",), runs=6, seed=40, vary=ALL)
    base = c.base_params("hybrid")
    plants = BatchPlant(run_params(c, "hybrid"))
    for i in range(c.runs):
        o = c.overrides(i)
        assert o["seed"] == 40 + i
        iy = inertia_draw(base["vehicle.iy0_kg_m2"], base["delta_iy"], 40 + i)
        assert plants.plants[i].iy == iy
        assert abs(o["delta_mu_deg"]) <= abs(base["delta_mu_deg"])
        assert all(0.0 <= v < 2 * math.pi for v in o["disturbance.phase_rad"])
        assert 0.0 <= o["disturbance_scale"] <= base["disturbance_scale"]
        # hfv-sim --seed 40+i flies the same inertia
        args = cli.build_parser().parse_args(["--seed", str(40 + i)])
        assert build_plant(cli.parameters_from_args(args)).iy == iy
    # each variation's value does not depend on what else is varied
    only_mu = Campaign(laws=("hybrid",), runs=6, seed=40, vary=("delta_mu_deg",))
    assert [only_mu.overrides(i)["delta_mu_deg"] for i in range(6)] == [c.overrides(i)["delta_mu_deg"]
                                                                       for i in range(6)]
    # inertia not varied: every run flies seed S's inertia, as hfv-sim --seed S
    assert {only_mu.overrides(i)["seed"] for i in range(6)} == {40}


def test_rerun_command_reproduces_the_run():
    c = Campaign(laws=("hybrid", "indi"), runs=4, seed=3, vary=ALL, sets=("duration_s=2.0",))
    res = run_campaign(c, progress="off")
    for law in c.laws:
        r = res["results"][law]
        i = r["worst"]["overall"]["run"]
        argv = shlex.split(r["worst"]["overall"]["command"])
        assert argv[0] == "hfv-sim"
        run = simulate(cli.parameters_from_args(cli.build_parser().parse_args(argv[1:])))
        theta = run.score()["channels"]["theta"]
        assert theta["settled"] == r["per_run"]["settled"][i]
        assert theta["ts_s"] == r["per_run"]["ts_s"][i]
        assert theta["ess"] == pytest.approx(r["per_run"]["ess"][i], rel=1e-9, abs=1e-15)
        assert run.iy_ratio == pytest.approx(r["per_run"]["iy_ratio"][i], rel=1e-15)


def test_statistics():
    c = Campaign(laws=("nominal", "hybrid"), runs=8, vary=("delta_iy", "delta_mu_deg"), sets=("duration_s=5.0",))
    res = run_campaign(c, progress="off")
    for law, r in res["results"].items():
        pr = r["per_run"]
        settled = np.array(pr["settled"])
        assert r["settle_rate"] == settled.mean()
        ess = np.array(pr["ess"])
        st = r["stats"]["ess"]
        assert st["mean"] == pytest.approx(ess.mean())
        assert st["p50"] == pytest.approx(np.median(ess))
        assert st["p5"] <= st["p50"] <= st["p95"] <= st["worst"] == ess.max()
        assert r["worst"]["ess"]["seed"] == int(np.argmax(ess))
        if settled.all():
            assert r["stats"]["ts_s"]["worst"] == max(pr["ts_s"])
        else:
            assert r["stats"]["ts_s"]["worst"] is None
            assert not pr["settled"][r["worst"]["overall"]["run"]]
    assert res["results"]["hybrid"]["settle_rate"] == 1.0
    text = montecarlo.table(res)
    assert "hybrid" in text and "ess (rad)" in text
    assert montecarlo.table(res, markdown=True).startswith("| law |")


def test_diverged_runs_are_counted_and_never_hidden_behind_the_others_statistics():
    """hybrid at 120 Hz with a 90 % inertia spread: most runs depart. Their ess is None (or above
    1 rad); before, the statistics were taken over the others and their worst (1.54e-3 rad) was
    shown as the campaign's worst, with no count of the diverged runs."""
    c = Campaign(laws=("hybrid",), runs=10, vary=("delta_iy",), sets=("control_rate_hz=120", "delta_iy=0.9"))
    res = run_campaign(c, progress="off")
    r = res["results"]["hybrid"]
    ess = r["per_run"]["ess"]
    div = [e is None or e > 1.0 for e in ess]
    assert 0 < sum(div) < len(div)  # the case: some diverge, some do not
    assert r["diverged_rate"] == sum(div) / len(div)
    kept = [e for e, d in zip(ess, div) if not d]
    assert r["stats"]["ess"]["mean"] == pytest.approx(np.mean(kept))
    assert r["stats"]["ess"]["worst"] is None and r["stats"]["ov_pct"]["worst"] is None
    assert div[r["worst"]["overall"]["run"]] and div[r["worst"]["ess"]["run"]]
    text = montecarlo.table(res)
    row = next(line for line in text.splitlines() if line.startswith("hybrid"))
    assert f"{100 * sum(div) / len(div):.1f} %" in row
    assert text.count("diverged") >= 1 + 4  # the column's head, and the worst of ess, ov and the activity


def test_deterministic_across_workers_and_chunks():
    kw = dict(laws=("hybrid", "indi_observer"), runs=6, seed=5, vary=ALL, sets=("duration_s=0.6",))
    one = run_campaign(Campaign(chunk_size=2, **kw), workers=1, progress="off")
    two = run_campaign(Campaign(chunk_size=2, **kw), workers=2, progress="off")
    assert strip(one) == strip(two)  # same chunks: bit for bit
    whole = run_campaign(Campaign(chunk_size=6, **kw), workers=1, progress="off")
    for law in kw["laws"]:
        a, b = one["results"][law]["per_run"], whole["results"][law]["per_run"]
        assert a["settled"] == b["settled"] and a["ts_s"] == b["ts_s"]
        np.testing.assert_allclose(a["ess"], b["ess"], rtol=1e-12, atol=1e-15)


def test_dask_backend_equals_local():
    pytest.importorskip("distributed", reason="the 'distributed' package is not installed")
    c = Campaign(laws=("hybrid",), runs=4, seed=2, vary=ALL, sets=("duration_s=0.5",), chunk_size=2)
    local = run_campaign(c, progress="off")
    dask = run_campaign(c, workers=2, backend="dask", progress="off")  # LocalCluster on 127.0.0.1, no dashboard
    assert dask["backend"] == "dask"
    assert strip(dask) == strip(local)


def read_per_run(path) -> dict[tuple[str, int], dict]:
    import csv
    with open(path, newline="") as f:
        return {(row["law"], int(row["run"])): row for row in csv.DictReader(f)}


def cell(v) -> str:
    return "" if v is None else str(v)  # what the csv module writes: repr of a float, round-trip exact


def expected_rows(res) -> dict[tuple[str, int], dict]:
    """The result's per-run table as the CSV spells it."""
    from hfv_control.sim.montecarlo import CHANNELS, PER_CHANNEL, PER_RUN
    out = {}
    for law, r in res["results"].items():
        t = r["per_run"]
        for i in range(res["runs"]):
            row = {"law": law, "run": str(i)}
            for k in PER_RUN:
                if k in PER_CHANNEL:
                    row.update({f"{k}.{ch}": cell(v) for ch, v in zip(CHANNELS, t[k][i])})
                else:
                    row[k] = cell(t[k][i])
            out[(law, i)] = row
    return out


@pytest.mark.parametrize("backend", ["local", "dask"])
def test_per_run_streamed_to_csv_is_the_result_table(tmp_path, monkeypatch, backend):
    """--per-run: every run's row written chunk by chunk, in run order (Dask: one chunk in flight
    per worker; chunks that come back out of order are the next test's), the same values as the
    table kept in the result; the statistics unchanged; no .part file left."""
    if backend == "dask":
        pytest.importorskip("distributed", reason="the 'distributed' package is not installed")
        from hfv_control.sim import montecarlo as mc
        monkeypatch.setattr(mc, "DASK_WINDOW", 1)
    c = Campaign(laws=("hybrid", "nominal"), runs=5, seed=3, vary=ALL, sets=("duration_s=0.4",), chunk_size=2)
    kept = run_campaign(c, progress="off")
    path = tmp_path / "runs.csv"
    streamed = run_campaign(c, progress="off", per_run=str(path), backend=backend, workers=2)
    assert streamed["per_run_file"] == str(path) and not (tmp_path / "runs.csv.part").exists()
    rows = read_per_run(path)
    assert list(rows) == [(law, i) for law in c.laws for i in range(c.runs)]  # run order
    assert rows == expected_rows(kept)
    streamed.pop("per_run_file")
    for law in c.laws:
        assert "per_run" not in streamed["results"][law]
        kept["results"][law].pop("per_run")
    assert strip(streamed) == strip(kept)


def test_per_run_rows_of_chunks_that_come_back_out_of_order_are_written_in_run_order(tmp_path):
    from hfv_control.sim.montecarlo import PerRunCsv, run_chunk
    c = Campaign(laws=("nominal",), runs=5, sets=("duration_s=0.05",), chunk_size=2)
    order = c.order()
    tasks = [c.task(*chunk) for chunk in order]
    results = [run_chunk(t) for t in tasks]
    out = PerRunCsv(tmp_path / "r.csv", order)
    for j in (2, 1):  # the last chunk, then the middle one: nothing can be written before the first
        out.add(tasks[j], results[j])
        assert out.next == 0 and len(out.waiting) == 3 - j
    out.add(tasks[0], results[0])
    assert out.next == 3 and not out.waiting
    out.close(whole=True)
    rows = read_per_run(tmp_path / "r.csv")
    assert [k for _, k in rows] == [0, 1, 2, 3, 4]
    assert [row["draw_seed"] for row in rows.values()] == [str(c.draw_seed(i)) for i in range(5)]


def test_per_run_refuses_a_directory(tmp_path):
    with pytest.raises(ParameterError, match="is a directory"):
        run_campaign(Campaign(laws=("nominal",), runs=1, sets=("duration_s=0.05",)), progress="off",
                     per_run=str(tmp_path))


def test_an_interrupted_campaign_leaves_no_per_run_file(tmp_path, monkeypatch):
    """Neither its own part-written table nor an older file under the name it was given."""
    from hfv_control.sim import montecarlo as mc
    real, calls = mc.run_chunk, []

    def failing(task, **kw):
        calls.append(task.start)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task, **kw)
    monkeypatch.setattr(mc, "run_chunk", failing)
    path = tmp_path / "runs.csv"
    path.write_text("an older campaign's table\n")
    with pytest.raises(KeyboardInterrupt):
        run_campaign(Campaign(laws=("hybrid",), runs=4, sets=("duration_s=0.1",), chunk_size=2), progress="off",
                     per_run=str(path))
    assert calls == [0, 2] and not (tmp_path / "runs.csv.part").exists()
    assert not path.exists()  # never the older campaign's table under this one's name


def test_a_streamed_campaign_holds_no_per_run_table(tmp_path):
    """What a --per-run campaign holds grows by the metric columns (49 B a run per law) and the
    statistics' temporary copies of them, not by the table (Python lists, ~0.7 KB a run): the
    peak traced memory of 1600 runs against 400 (measured: +244 kB streamed, +845 kB kept)."""
    import gc
    import tracemalloc

    def peak(runs: int, per_run) -> int:
        c = Campaign(laws=("nominal",), runs=runs, sets=("duration_s=0.002",), chunk_size=100)
        gc.collect()
        tracemalloc.start()
        try:
            run_campaign(c, progress="off", per_run=per_run)
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    out = str(tmp_path / "r.csv")
    peak(100, out)  # the kernels loaded, the caches filled
    grow_streamed = peak(1600, out) - peak(400, out)
    grow_kept = peak(1600, None) - peak(400, None)
    print(f"1200 more runs: +{grow_streamed / 1e3:.0f} kB streamed, +{grow_kept / 1e3:.0f} kB kept")
    assert grow_streamed < 1200 * 300, grow_streamed
    assert grow_kept > 2 * grow_streamed, (grow_kept, grow_streamed)


def test_local_cluster_is_loopback_without_dashboard():
    pytest.importorskip("distributed", reason="the 'distributed' package is not installed")
    with local_cluster(1) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert cluster.scheduler_spec["options"]["dashboard"] is False  # no Bokeh dashboard
        # what HTTP the scheduler still serves (health, metrics) is on the loopback too
        assert cluster.scheduler.http_server.address == "127.0.0.1"


def test_cli_json_plot_and_errors(tmp_path, capsys):
    js, png = tmp_path / "mc.json", tmp_path / "mc.png"
    argv = ["--runs", "3", "--duration", "0.5", "--laws", "nominal,indi", "--vary", "delta_iy,disturbance_phase",
            "--json", str(js), "--plot", str(png), "--progress", "off"]
    assert montecarlo.main(argv) == 0
    out = capsys.readouterr().out
    assert "worst run" in out and "hfv-sim --scenario paper_harsh --law indi" in out
    res = json.loads(js.read_text())
    assert res["runs"] == 3 and set(res["results"]) == {"nominal", "indi"}
    assert res["vary"] == ["delta_iy", "disturbance_phase"] and res["duration_s"] == 0.5
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    for bad in (["--vary", "wind"], ["--laws", "pid"], ["--runs", "0"], ["--set", "seed=3"], ["--set", "delta_iy=7"]):
        assert montecarlo.main(bad + ["--progress", "off"]) == 2
        assert "hfv-montecarlo: error:" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:  # a usage error, refused by the parser as argparse's are
        montecarlo.main(["--scheduler", "tcp://127.0.0.1:1", "--progress", "off"])
    assert stop.value.code == 2
    assert capsys.readouterr().err == ("hfv-montecarlo: error: --scheduler needs --backend dask"
                                       " (see hfv-montecarlo --help)\n")
    with pytest.raises(ParameterError):
        Campaign(runs=2, vary=("nope",))


def test_cli_per_run_csv_json_and_plot(tmp_path, capsys):
    js, png, runs = tmp_path / "mc.json", tmp_path / "mc.png", tmp_path / "runs.csv"
    argv = ["--runs", "3", "--duration", "0.5", "--laws", "nominal,hybrid", "--json", str(js), "--plot", str(png),
            "--per-run", str(runs), "--progress", "off", "--chunk-size", "2"]
    assert montecarlo.main(argv) == 0
    res = json.loads(js.read_text())
    assert res["per_run_file"] == str(runs) and all("per_run" not in r for r in res["results"].values())
    rows = read_per_run(runs)
    assert len(rows) == 6 and png.read_bytes()[:4] == b"\x89PNG"
    # the plot's data: the CSV's column, the same values as the table a run without --per-run keeps
    kept = run_campaign(montecarlo.campaign_from_args(montecarlo.build_parser().parse_args(argv)), progress="off")
    from_csv, from_table = montecarlo.per_run_columns(res, montecarlo.METRICS), montecarlo.per_run_columns(
        kept, montecarlo.METRICS)
    for law in ("nominal", "hybrid"):
        for m in montecarlo.METRICS:
            np.testing.assert_array_equal(from_csv[law][m], from_table[law][m])
        np.testing.assert_array_equal(from_csv[law]["ess"], np.array(kept["results"][law]["per_run"]["ess"], float))
        assert from_csv[law]["ess"].size == 3
    assert montecarlo.main(argv[:-6] + ["--per-run", str(tmp_path / "no" / "such.csv"), "--progress", "off"]) == 2
    assert "--per-run" in capsys.readouterr().err


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar():
    """In runs: a bar on a terminal (auto), lines from the start into a pipe (on), nothing into a
    pipe for auto, nothing at all for off."""
    s = FakeTTY()
    bar = progress_bar(10, mode="auto", stream=s, after_s=0.0)
    bar.update(5)
    bar.update(5)
    bar.close()
    assert "| 10/10 runs [" in s.getvalue() and "100%|" in s.getvalue()
    piped = io.StringIO()
    bar = progress_bar(10, mode="on", stream=piped)
    bar.update(10)
    bar.close()
    assert [line.split(",")[0] for line in piped.getvalue().splitlines()] == [
        "hfv-montecarlo: 0/10 runs (0 %)", "hfv-montecarlo: 10/10 runs (100 %)"]
    assert "\r" not in piped.getvalue()
    quiet = io.StringIO()
    bar = progress_bar(10, mode="auto", stream=quiet, after_s=0.0)  # not a terminal: nothing
    bar.update(10)
    bar.close()
    assert quiet.getvalue() == ""
    off = FakeTTY()
    bar = progress_bar(10, mode="off", stream=off, after_s=0.0)
    bar.update(10)
    bar.close()
    assert off.getvalue() == ""


@pytest.mark.parametrize("profile", ["paper", "custom", "none"])
def test_batch_disturbance_is_the_profile(profile):
    """The compiled d(t) of a batch (per-run phase and scale) == the profile's formula, computed
    here with numpy: scale [t >= start] (bias + amp sin(omega t + phase))."""
    from hfv_control.sim.scenarios import run_parameters
    from hfv_plant.disturbance import PAPER_AMPLITUDE, PAPER_OMEGA, disturbance_cfgs
    from hfv_kernels.step import disturbance_batch

    base = run_parameters("paper_harsh", sets={
        "disturbance.profile": profile, "disturbance.amplitude": [0.02, -0.1, 0.05],
        "disturbance.frequency_rad_s": [0.5, 3.0, 7.0], "disturbance.bias": [0.01, 0.0, -0.02],
        "disturbance.start_s": 0.25, "disturbance_scale": 1.5})
    ps = [SCHEMA.resolve({"disturbance.phase_rad": [0.1 * i, -0.3 * i, 2.0], "disturbance_scale": 0.5 * i},
                         base=base) for i in range(4)]
    t = np.arange(1001) * 1e-3
    cfgs = disturbance_cfgs(ps)
    for k in (0, 249, 250, 251, 777, 1000):
        d = np.empty((len(ps), 3))
        disturbance_batch(cfgs, t[k], d)
        for i, p in enumerate(ps):
            if profile == "none" or t[k] < 0.25:
                want = np.zeros(3)
            else:
                amp, omega, bias = ((np.array(PAPER_AMPLITUDE), np.array(PAPER_OMEGA), 0.0) if profile == "paper" else
                                    (np.array([0.02, -0.1, 0.05]), np.array([0.5, 3.0, 7.0]),
                                     np.array([0.01, 0.0, -0.02])))
                phase = np.array(p["disturbance.phase_rad"])
                want = p["disturbance_scale"] * (bias + amp * np.sin(omega * t[k] + phase))
            np.testing.assert_allclose(d[i], want, rtol=0, atol=1e-15)


@pytest.mark.parametrize("law", ["hybrid", "indi_observer"])
def test_single_run_is_the_node_loop_bit_for_bit(law):
    """simulate() (a batch of one) takes the nodes' arithmetic: PlantStepper, Disturbance(t_k), and for
    INDI the qdot of hfv_plant.model.outputs with the held input, so a lockstep ROS run can match exactly."""
    from hfv_control.sim.scenarios import run_parameters
    from hfv_control.core.laws import Law, reference_from_params
    from hfv_plant.plant import period_ns
    from hfv_plant.plant import PlantStepper, step_count
    from hfv_plant.disturbance import disturbance_from_params
    from hfv_plant.model import outputs

    p = run_parameters("paper_harsh", law=law, sets={"seed": 3, "duration_s": 0.5,
                                                      "disturbance.phase_rad": [0.3, 0.2, 0.1]})
    plant = build_plant(p)
    law_, stepper, dist = Law(p, plant.a0, plant.b0), PlantStepper(plant, p), disturbance_from_params(p)
    r, h_ns, n = reference_from_params(p), period_ns(p["control_rate_hz"]), step_count(p)
    x = np.array([p["x0"]], float)
    law_.reset(x)
    u_held, d_held, xs = np.zeros(1), np.zeros((1, 3)), []
    for k in range(n + 1):
        qdot = outputs(x, u_held, d_held, plant.a, plant.b, plant.vehicle)[:, 4]
        u = law_.step(x, r, qdot) if law_.needs_qdot else law_.step(x, r)
        d = dist((k * h_ns) * 1e-9)
        xs.append(x[0])
        if k < n:
            x = stepper.step(x, u, d)
        u_held, d_held = u, np.atleast_2d(d)
    np.testing.assert_array_equal(np.array(xs), simulate(p).x)


def test_actuator_and_sensor_variations():
    """Delay, servo bandwidth and sensor noise drawn per run within their ranges, after the
    earlier draws (which do not change); the laws keep the nominal actuator; each run's hfv-sim
    command flies it again; the elevator activity is the RMS of the elevator flown and its rate."""
    vary = ("delta_iy", "elevator_delay_steps=2:6", "elevator_bandwidth_rad_s", "sensor_noise")
    c = Campaign(scenario="paper_realistic", laws=("nominal", "indi_observer"), runs=6, seed=2, vary=vary,
                 sets=("duration_s=2.0",))
    assert c.ranges == {"elevator_delay_steps": (2.0, 6.0), "elevator_bandwidth_rad_s": (30.0, 120.0),
                        "sensor_noise": (0.0, 2.0)}
    base = c.base_params("nominal")
    assert base["model.actuator"] == "custom" and base["model.elevator_bandwidth_rad_s"] == 60.0
    assert base["model.elevator_delay_steps"] == 5
    plain = Campaign(scenario="paper_realistic", laws=("nominal",), runs=6, seed=2, vary=("delta_iy",))
    delays = set()
    for i in range(c.runs):
        o = c.overrides(i)
        assert o["seed"] == plain.overrides(i)["seed"] == 2 + i
        assert isinstance(o["elevator_delay_steps"], int) and 2 <= o["elevator_delay_steps"] <= 6
        delays.add(o["elevator_delay_steps"])
        assert 30.0 <= o["elevator_bandwidth_rad_s"] <= 120.0
        f = o["sensor.qdot_noise_std"] / base["sensor.qdot_noise_std"]
        assert 0.0 <= f <= 2.0
        assert o["sensor.noise_std"] == pytest.approx(tuple(f * v for v in base["sensor.noise_std"]), rel=1e-12)
    assert len(delays) > 1
    res = run_campaign(c, progress="off")
    h = 1e-3
    for law in c.laws:
        r = res["results"][law]
        for i in (0, r["worst"]["overall"]["run"]):
            argv = c.rerun_command(law, i)[1:]
            run = simulate(cli.parameters_from_args(cli.build_parser().parse_args(argv)))
            theta = run.score()["channels"]["theta"]
            assert theta["ess"] == pytest.approx(r["per_run"]["ess"][i], rel=1e-9, abs=1e-15)
            ua = run.u_applied[:-1]
            rate = np.diff(np.concatenate([[0.0], ua])) / h
            assert r["per_run"]["u_rms_deg"][i] == pytest.approx(np.degrees(np.sqrt(np.mean(ua ** 2))), rel=1e-9)
            assert r["per_run"]["rate_rms_deg_s"][i] == pytest.approx(np.degrees(np.sqrt(np.mean(rate ** 2))),
                                                                      rel=1e-9)
        st = r["stats"]["u_rms_deg"]
        assert st["mean"] == pytest.approx(np.mean(r["per_run"]["u_rms_deg"]))
    text = montecarlo.table(res)
    assert "u rms (deg)" in text and "u' rms (deg/s)" in text
    out = io.StringIO()
    montecarlo.print_report(res, out)
    assert "ranges: elevator_delay_steps 2..6" in out.getvalue() and "nominal actuator" in out.getvalue()


@pytest.mark.parametrize("scenario, vary, message", [
    ("paper_harsh", ("elevator_bandwidth_rad_s",), "servo is ideal"),
    ("paper_harsh", ("sensor_noise",), "no sensor noise to scale"),
    ("paper_harsh", ("delta_iy=1:2",), "takes no range"),
    ("paper_harsh", ("elevator_delay_steps=1.5:3",), "whole control periods"),
    ("paper_harsh", ("elevator_delay_steps=3:1",), "0 <= LO <= HI"),
    ("paper_harsh", ("elevator_bandwidth_rad_s=0:10",), "LO must be > 0"),
    ("paper_harsh", ("elevator_delay_steps", "elevator_delay_steps"), "listed twice"),
])
def test_variation_refusals(scenario, vary, message):
    with pytest.raises(ParameterError, match=message):
        Campaign(scenario=scenario, laws=("nominal",), runs=2, vary=vary)


def test_a_fixed_inertia_is_not_varied():
    """``iy_ratio`` fixes the truth's inertia: varying delta_iy over it would fly the same runs."""
    with pytest.raises(ParameterError, match="iy_ratio fixes every run's inertia"):
        Campaign(scenario="paper_harsh", laws=("nominal",), runs=2, vary=("delta_iy",), sets=("iy_ratio=0.8",))
    c = Campaign(scenario="paper_harsh", laws=("nominal",), runs=2, vary=("disturbance_phase",), sets=("iy_ratio=0.8",))
    res = run_campaign(c, progress="off")
    assert res["results"]["nominal"]["per_run"]["iy_ratio"] == pytest.approx([0.8, 0.8], rel=1e-15)


def test_a_batch_refuses_per_run_actuators_the_law_would_assume():
    """With model.actuator: plant the law would assume each run's own actuator, but a batch has one law."""
    p = SCHEMA.defaults()
    with pytest.raises(ValueError, match="model.actuator: plant"):
        simulate_batch([p, dict(p, elevator_delay_steps=3)], record="theta")
    q = dict(p, **{"model.actuator": "custom"})
    assert simulate_batch([q, dict(q, elevator_delay_steps=3)], record="theta").theta_results.shape[0] == 2


def test_box_plots_name_the_spec_limit_and_say_why_a_box_or_a_panel_is_empty():
    """Each panel's y axis carries its unit and its dashed line is the specification's limit,
    labelled so (not a 'margin'). paper_harsh, 5 s: hybrid settles, nominal does not, so the ts
    panel says 'no run settled' at nominal's place; 2 s (the ess window is the whole flight):
    no run of either law settles, and the empty ts panel says why across it."""
    res = run_campaign(Campaign(laws=("nominal", "hybrid"), runs=3, sets=("duration_s=5",)), progress="off")
    axes = montecarlo.figure(res).axes
    assert [ax.get_ylabel() for ax in axes] == ["ts (s)", "ess (rad)", "ov (%)"]
    spec = [[ln for ln in ax.get_lines() if ln.get_label().startswith("spec limit")] for ax in axes]
    assert [ln.get_label() for (ln,) in spec] == ["spec limit: ts <= 3 s", "spec limit: ess <= 0.0015 rad",
                                                  "spec limit: ov <= 3 %"]
    assert [ln.get_ydata()[0] for (ln,) in spec] == [res["margins"][m] for m in montecarlo.METRICS]
    assert not any("margin" in ln.get_label() for ax in axes for ln in ax.get_lines())
    ts = axes[0]
    assert [res["results"][law]["settle_rate"] for law in ("nominal", "hybrid")] == [0.0, 1.0]
    assert [(t.get_text(), t.get_position()[0]) for t in ts.texts] == [("no run settled", 1)]
    fig = montecarlo.figure(run_campaign(Campaign(laws=("nominal", "hybrid"), runs=2, sets=("duration_s=2",)),
                                         progress="off"))
    ts = fig.axes[0]
    assert [t.get_text() for t in ts.texts] == [
        "no run of any law settled: no ts to show\n(ts is taken on the settled runs only)"]
    assert ts.get_ylim() == (0.0, 6.0)  # the limit in view, not an empty axis scaled on nothing
    assert [t.get_text() for t in fig.legends[0].get_texts()][0] == "spec limit: ts <= 3 s"
