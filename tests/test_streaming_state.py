"""Chunked runs and saved state (issue 10, items 6 and 10).

* ``StreamingFilter.run`` chunk after chunk, ``StreamingTracker.run`` and
  ``simulate_chunk`` give, bit for bit (np.array_equal), the rows of the one-shot
  ``estimate``, ``track`` and ``simulate`` (chunks of 1, 7 and the whole record), for
  every method.
* A filter or tracker pickled, deep-copied, copied or checkpointed (to bytes and to a
  file) after k steps continues exactly as the original does; a copy is independent.
* A bad checkpoint (corrupted, truncated, another version, another model, not a
  checkpoint) is one clear error; a filter used by two threads at once says so.
"""

from __future__ import annotations

import copy
import pickle
import threading

import numpy as np
import pytest

import sandlash
from sandlash import io, scenarios
from sandlash.simulate import SimulationState, draw_noise, simulate_chunk

N = 120
# small clouds keep the particle filters quick; the bit-identity does not depend on size
OPTIONS = {"mkf": {}, "skf": {}, "kf": {}, "ukf": {}, "pf": {"particles": 60, "seed": 3},
           "rbpf": {"particles": 40, "seed": 5}}
FIELDS = ("x", "P", "zone", "v", "updated", "innovation", "innovation_cov", "ess")
TRACK_FIELDS = ("t", "d1", "d2", "m2", "d1_std", "gap", "gap_std", "theta_cov", "x", "P", "zone", "v", "updated",
                "innovation", "innovation_cov")


@pytest.fixture(scope="module")
def record():
    sc = scenarios.paper_sim()
    traj = sandlash.simulate(sc.system, sc.u[:N], seed=4, x0=sc.x0)
    y = traj.y.copy()
    y[[9, 10, 57]] = np.nan  # missing measurements
    return sc, traj.u, y


def _filter(sc, method):
    return sandlash.StreamingFilter(sc.system, method, x0=sc.prior_x0, P0=sc.prior_P0, **OPTIONS[method])


def _same(a, b, fields, what):
    for f in fields:
        x, y = getattr(a, f), getattr(b, f)
        assert np.array_equal(x, y, equal_nan=True), f"{what}: {f} differs"


def _concat(parts, fields):
    return {f: np.concatenate([getattr(p, f) for p in parts]) for f in fields}


class _Rows:
    def __init__(self, d):
        self.__dict__.update(d)


def _chunks(total, size):
    return [(a, min(a + size, total)) for a in range(1, total, size)]


@pytest.mark.parametrize("chunk", [1, 7, N - 1])
@pytest.mark.parametrize("method", list(OPTIONS))
def test_a_run_in_chunks_is_the_batch_estimate_bit_for_bit(record, method, chunk):
    sc, u, y = record
    want = sandlash.estimate(sc.system, u, y, method, x0=sc.prior_x0, P0=sc.prior_P0, **OPTIONS[method])
    f = _filter(sc, method)
    parts = [f.current()]
    for a, b in _chunks(N, chunk):
        parts.append(f.run(u[a - 1:b - 1], y[a:b]))
    got = _Rows(_concat(parts, FIELDS))
    _same(got, want, FIELDS, f"{method} in chunks of {chunk}")
    assert f.k == N - 1


@pytest.mark.parametrize("method", list(OPTIONS))
def test_run_is_step_row_by_row(record, method):
    sc, u, y = record
    f, g = _filter(sc, method), _filter(sc, method)
    rows = f.run(u[:30], y[1:31])
    for i in range(30):
        st = g.step(u[i], y[i + 1])
        for name in ("x", "P", "v", "innovation", "innovation_cov", "ess"):
            assert np.array_equal(np.asarray(getattr(rows, name)[i]), np.asarray(getattr(st, name)), equal_nan=True), \
                (method, i, name)
        assert rows.zone[i] == st.zone and rows.updated[i] == st.updated
    # an empty chunk takes no step
    assert f.run(np.zeros(0), np.zeros((0, 1))).steps == 0 and f.k == 30


def test_a_bad_chunk_names_the_row_and_takes_no_step(record):
    sc, u, y = record
    f = _filter(sc, "skf")
    bad = u[:5].copy()
    bad[3] = np.inf
    with pytest.raises(ValueError, match=r"u_prev\[3\]"):
        f.run(bad, y[1:6])
    with pytest.raises(ValueError, match="rows but u has"):
        f.run(u[:5], y[1:5])
    assert f.k == 0


@pytest.mark.parametrize("chunk", [1, 7, N - 1])
def test_the_streaming_tracker_is_track_bit_for_bit(record, chunk):
    sc, u, y = record
    kw = dict(drift=(2e-4, 1e-4), d_std0=0.03, x0=sc.prior_x0)
    want = sandlash.track(sc.system, u, y, **kw)
    t = sandlash.StreamingTracker(sc.system, **kw)
    parts = [t.current()]
    for a, b in _chunks(N, chunk):
        parts.append(t.run(u[a - 1:b - 1], y[a:b]))
    _same(_Rows(_concat(parts, TRACK_FIELDS)), want, TRACK_FIELDS, f"tracker in chunks of {chunk}")
    assert parts[0].tracked == want.tracked and np.array_equal(parts[-1].drift, want.drift)
    # step is one row of run
    s = sandlash.StreamingTracker(sc.system, **kw)
    one = s.step(u[0], y[1])
    assert np.array_equal(one.x[0], want.x[1]) and np.array_equal(one.gap, want.gap[1:2])


@pytest.mark.parametrize("chunk", [1, 7, N])
def test_a_simulation_in_chunks_is_the_one_shot_run(record, chunk):
    sc, u, _ = record
    whole = sandlash.simulate(sc.system, u, seed=11, x0=sc.x0)
    wear = np.linspace(0.0, 0.05, N)
    worn = sandlash.simulate_wear(sc.system, u, d1=sc.system.backlash.d1 + wear, seed=11, x0=sc.x0)
    rng = np.random.default_rng(11)
    w, r = draw_noise(sc.system, N, rng)
    fields = ("t", "x", "y", "x_clean", "y_clean", "o", "v", "zone", "w", "r")
    for schedule, want in ((None, whole), (sc.system.backlash.d1 + wear, worn)):
        state = SimulationState.start(sc.system, sc.x0)
        parts = []
        for a in range(0, N, chunk):
            b = min(a + chunk, N)
            d1 = None if schedule is None else schedule[a:b]
            part, state = simulate_chunk(sc.system, u[a:b], w[a:b], r[a:b], start=state, d1=d1)
            parts.append(part)
            # the state to go on from: the memory of the chunk's last step
            assert state.k == b and state.o_prev == part.o[-1] and state.v_prev == part.v[-1]
        _same(_Rows(_concat(parts, fields)), want, fields, f"simulation in chunks of {chunk}")


def test_a_simulation_state_of_another_size_is_refused(record):
    sc, u, _ = record
    bad = SimulationState(k=0, x=np.zeros(3), x_clean=np.zeros(3), o_prev=np.nan, v_prev=0.0, o_prev_clean=np.nan,
                          v_prev_clean=0.0)
    with pytest.raises(ValueError, match="start.x and start.x_clean must have 4 entries"):
        simulate_chunk(sc.system, u[:3], np.zeros((3, 4)), np.zeros((3, 1)), start=bad)
    with pytest.raises(ValueError, match="v_prev"):
        simulate_chunk(sc.system, u[:3], np.zeros((3, 4)), np.zeros((3, 1)),
                       start=SimulationState(k=0, x=np.zeros(4), x_clean=np.zeros(4), o_prev=0.0, v_prev=np.nan,
                                             o_prev_clean=0.0, v_prev_clean=0.0))


# ---- saved, copied and resumed ----

K = 40  # steps taken before the copy


def _restorers(tmp_path, cls):
    path = tmp_path / "f.ckpt"

    def via_file(f):
        io.save_checkpoint(path, f)
        return io.load_checkpoint(path, f.system)

    return {
        "pickle": lambda f: pickle.loads(pickle.dumps(f)),
        "deepcopy": copy.deepcopy,
        "copy": copy.copy,
        "checkpoint": lambda f: cls.from_checkpoint(f.checkpoint(), f.system),
        "file": via_file,
    }


HOWS = ("pickle", "deepcopy", "copy", "checkpoint", "file")


@pytest.mark.parametrize("how", HOWS)
@pytest.mark.parametrize("method", list(OPTIONS))
def test_a_restored_filter_continues_bit_for_bit(record, tmp_path, method, how):
    sc, u, y = record
    want = sandlash.estimate(sc.system, u, y, method, x0=sc.prior_x0, P0=sc.prior_P0, **OPTIONS[method])
    f = _filter(sc, method)
    f.run(u[:K], y[1:K + 1])
    g = _restorers(tmp_path, sandlash.StreamingFilter)[how](f)
    assert type(g) is sandlash.StreamingFilter and g.method == method and g.k == K
    # both go on, each on its own state, and both give the one-shot rows
    a = g.run(u[K:N - 1], y[K + 1:N])
    b = f.run(u[K:N - 1], y[K + 1:N])
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(want, name)[K + 1:], equal_nan=True), (method, how, name)
        assert np.array_equal(getattr(b, name), getattr(want, name)[K + 1:], equal_nan=True), (method, how, name)
    if method in ("pf", "rbpf"):
        assert np.array_equal(g.particle_states, f.particle_states) and np.array_equal(g.weights, f.weights)


@pytest.mark.parametrize("method", list(OPTIONS))
def test_a_copy_does_not_move_the_original(record, method):
    sc, u, y = record
    f = _filter(sc, method)
    f.run(u[:5], y[1:6])
    x = f.state().x.copy()
    for c in (copy.copy(f), copy.deepcopy(f)):
        c.run(u[5:20], y[6:21])
        assert c.k == 20 and f.k == 5
        assert np.array_equal(f.state().x, x)


@pytest.mark.parametrize("how", HOWS)
def test_a_restored_tracker_continues_bit_for_bit(record, tmp_path, how):
    sc, u, y = record
    want = sandlash.track(sc.system, u, y, drift=1e-4, track_m2=True)
    t = sandlash.StreamingTracker(sc.system, drift=1e-4, track_m2=True)
    t.run(u[:K], y[1:K + 1])
    s = _restorers(tmp_path, sandlash.StreamingTracker)[how](t)
    assert type(s) is sandlash.StreamingTracker and s.k == K
    a, b = s.run(u[K:N - 1], y[K + 1:N]), t.run(u[K:N - 1], y[K + 1:N])
    for name in TRACK_FIELDS:
        assert np.array_equal(getattr(a, name), getattr(want, name)[K + 1:], equal_nan=True), (how, name)
        assert np.array_equal(getattr(b, name), getattr(want, name)[K + 1:], equal_nan=True), (how, name)
    assert a.tracked == want.tracked == ("d1", "d2", "m2") and np.array_equal(a.drift, want.drift)


def test_the_model_and_the_system_pickle_and_copy(record):
    sc, u, y = record
    cm = sc.system.core_model
    back = pickle.loads(pickle.dumps(cm))
    for name in ("A1", "A2", "A3", "A_kf", "B", "C", "eta1", "eta2", "eta3"):
        assert np.array_equal(getattr(back.switched(), name), getattr(cm.switched(), name)), name
    for other in (pickle.loads(pickle.dumps(sc.system)), copy.deepcopy(sc.system), copy.copy(sc.system)):
        assert other == sc.system
        est = sandlash.estimate(other, u, y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0)
        assert np.array_equal(est.x, sandlash.estimate(sc.system, u, y, "mkf", x0=sc.prior_x0, P0=sc.prior_P0).x)


# ---- bad checkpoints ----

def _data(sc):
    f = _filter(sc, "ukf")
    return f.checkpoint()


@pytest.mark.parametrize("damage, message", [
    (lambda d: d[:-1], "truncated"),
    (lambda d: d[:10], "not a sandlash checkpoint"),
    (lambda d: b"x" + d[1:], "not a sandlash checkpoint"),
    (lambda d: d + b"\0", "trailing bytes"),
    (lambda d: d[:100] + bytes([d[100] ^ 0x40]) + d[101:], "corrupted"),
    (lambda d: d[:20] + (7).to_bytes(4, "little") + d[24:], "format version 7; this sandlash reads version 2"),
    (lambda d: b"", "not a sandlash checkpoint"),
])
def test_a_bad_checkpoint_is_one_clear_error(record, damage, message):
    sc, _, _ = record
    with pytest.raises(ValueError, match=message):
        sandlash.StreamingFilter.from_checkpoint(damage(_data(sc)), sc.system)


def test_a_checkpoint_is_checked_against_its_model_and_kind(record):
    sc, _, _ = record
    data = _data(sc)
    b = sc.system.backlash
    other = sandlash.SandwichSystem(sc.system.l1, sandlash.Backlash(m1=b.m1, m2=b.m2, d1=b.d1 + 0.01, d2=b.d2, v0=b.v0),
                                    sc.system.l2, Q=sc.system.Q, R=sc.system.R, dt=sc.system.dt)
    with pytest.raises(ValueError, match=r"made for another model: the backlash \(m1, m2, d1, d2, v0\) differs"):
        sandlash.StreamingFilter.from_checkpoint(data, other)
    noisier = sandlash.SandwichSystem(sc.system.l1, b, sc.system.l2, Q=sc.system.Q, R=2 * sc.system.R, dt=sc.system.dt)
    with pytest.raises(ValueError, match="made for another model: R differs"):
        sandlash.StreamingFilter.from_checkpoint(data, noisier)
    with pytest.raises(ValueError, match="holds a filter, not a backlash tracker"):
        sandlash.StreamingTracker.from_checkpoint(data, sc.system)
    t = sandlash.StreamingTracker(sc.system)
    with pytest.raises(ValueError, match="holds a backlash tracker, not a filter"):
        sandlash.StreamingFilter.from_checkpoint(t.checkpoint(), sc.system)


def test_a_bad_checkpoint_file_names_the_file(record, tmp_path):
    sc, _, _ = record
    path = tmp_path / "bad.ckpt"
    path.write_bytes(_data(sc)[:-3])
    with pytest.raises(io.InputError, match=rf"^{path}: checkpoint is truncated"):
        io.load_checkpoint(path, sc.system)
    with pytest.raises(io.InputError, match=rf"^{tmp_path / 'missing.ckpt'}: cannot read the checkpoint"):
        io.load_checkpoint(tmp_path / "missing.ckpt", sc.system)
    # a failed save leaves no file behind and an existing one untouched
    good = tmp_path / "good.ckpt"
    io.save_checkpoint(good, _filter(sc, "kf"))
    before = good.read_bytes()
    with pytest.raises(ValueError, match="obj must be"):
        io.save_checkpoint(good, "not a filter")
    assert good.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["bad.ckpt", "good.ckpt"]


# ---- threads ----

def test_a_filter_used_by_two_threads_says_so(record):
    sc, u, y = record
    # long enough a run (GIL released) that the main thread meets it
    uu, yy = np.tile(u, 3), np.tile(y, (3, 1))
    f = sandlash.StreamingFilter(sc.system, "pf", x0=sc.prior_x0, P0=sc.prior_P0, particles=20000, seed=1)
    ref = sandlash.StreamingFilter(sc.system, "pf", x0=sc.prior_x0, P0=sc.prior_P0, particles=20000, seed=1)
    out = {}
    started = threading.Event()

    def work():
        started.set()
        out["rows"] = f.run(uu[:-1], yy[1:])

    th = threading.Thread(target=work)
    th.start()
    started.wait()
    errors = []
    calls = (f.state, lambda: copy.copy(f), lambda: f.k)
    i = 0
    while th.is_alive():
        try:
            calls[i % 3]()  # reads and copies: they change nothing, so the run's rows are known
        except RuntimeError as e:
            errors.append(str(e))
        i += 1
    th.join()
    assert errors, "the main thread never met the running filter"
    assert all('StreamingFilter (method "pf") is in use by another thread' in e for e in errors), errors[0]
    assert np.array_equal(out["rows"].x, ref.run(uu[:-1], yy[1:]).x)
    assert f.k == len(uu) - 1


def _fnv1a(data: bytes) -> int:
    # the checksum as the format defines it: FNV-1a, 64 bits
    h = 0xcbf29ce484222325
    for b in data:
        h = ((h ^ b) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return h


def test_a_checkpoint_with_a_valid_checksum_but_a_broken_state_is_refused(record):
    sc, _, _ = record
    data = _data(sc)
    head = 20 + 4 + 1 + 8
    payload = data[head:-8][:-50]  # the state cut short, the envelope made consistent again
    body = data[:25] + len(payload).to_bytes(8, "little") + payload
    forged = body + _fnv1a(body).to_bytes(8, "little")
    with pytest.raises(ValueError, match="checkpoint is corrupted .its state does not decode"):
        sandlash.StreamingFilter.from_checkpoint(forged, sc.system)
    # the envelope of a good one is what the test computes (its checksum is FNV-1a)
    assert int.from_bytes(data[-8:], "little") == _fnv1a(data[:-8])


def _spec_length(system) -> int:
    # the postcard encoding of the model's description that opens a payload: n1, n2, p
    # as one-byte varints, then A11, B11, C1, (the backlash: 5 floats), A22, B22, C2, Q,
    # R, each vector a one-byte length and its floats
    n1, n2, p = system.n1, system.n2, system.p
    vectors = [n1 * n1, n1, n1, n2 * n2, n2, p * n2, (n1 + n2) ** 2, p * p]
    return 3 + 5 * 8 + sum(1 + 8 * v for v in vectors)


def test_a_state_that_does_not_fit_its_model_is_refused(record):
    # a forged checkpoint with a valid checksum: the state of a filter for n1 = 2, n2 = 2
    # behind the description of a model with n1 = 1, n2 = 3 (the same n)
    sc, _, _ = record
    other = sandlash.SandwichSystem(([[0.5]], [1.0], [[1.0]]), sc.system.backlash,
                                    (np.diag([0.5, 0.4, 0.3]), [1.0, 0.0, 0.0], [[1.0, 0.0, 0.0]]), Q=1e-3, R=1e-2)
    head = 20 + 4 + 1 + 8
    mine, theirs = _filter(sc, "mkf").checkpoint(), sandlash.StreamingFilter(other, "mkf").checkpoint()
    state = mine[head:-8][_spec_length(sc.system):]
    payload = theirs[head:-8][:_spec_length(other)] + state
    body = mine[:25] + len(payload).to_bytes(8, "little") + payload
    forged = body + _fnv1a(body).to_bytes(8, "little")
    with pytest.raises(ValueError, match="its state does not fit its model"):
        sandlash.StreamingFilter.from_checkpoint(forged, other)
    # the layout the forgery assumes is the real one: the description cut from another
    # filter's checkpoint of the same system, put before this state, restores it
    same = _filter(sc, "kf").checkpoint()[head:-8][:_spec_length(sc.system)]
    payload = same + state
    body = mine[:25] + len(payload).to_bytes(8, "little") + payload
    back = sandlash.StreamingFilter.from_checkpoint(body + _fnv1a(body).to_bytes(8, "little"), sc.system)
    assert back.method == "mkf" and np.array_equal(back.state().P, _filter(sc, "mkf").state().P)
