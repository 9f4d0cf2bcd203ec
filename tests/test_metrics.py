import numpy as np
import pytest

from g2p.metrics import dtw, episode_metrics, ndtw, path_length


def xz(*pts):
    return np.array([[x, 0.0, z] for x, z in pts])


def euclid_to(goal):
    return lambda p: np.linalg.norm(np.asarray(p) - goal, axis=1)


REF = xz((0, 0), (1, 0), (2, 0))
DETOUR = xz((0, 0), (0, 1), (1, 1), (2, 1), (2, 0))
GOAL = np.array([2.0, 0, 0])


def test_shortest_path_is_perfect():
    m = episode_metrics(REF, REF, True, euclid_to(GOAL))
    assert (m.ne, m.success, m.oracle_success, m.spl, m.ndtw, m.sdtw) == (0.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    assert m.path_length == 2.0 and m.reachable


def test_detour_hand_computed():
    # optimal warping, worked by hand on the 5x3 cost matrix:
    # P0-R0 (0) + P1-R0 (1) + P2-R1 (1) + P3-R2 (1) + P4-R2 (0) = 3.0
    assert dtw(DETOUR, REF) == pytest.approx(3.0)
    m = episode_metrics(DETOUR, REF, True, euclid_to(GOAL))
    assert m.path_length == pytest.approx(4.0)
    assert m.spl == pytest.approx(2.0 / 4.0)
    assert m.ndtw == pytest.approx(np.exp(-3.0 / (3 * 3.0)))
    assert m.sdtw == pytest.approx(m.ndtw)


def test_success_needs_stop_and_distance():
    no_stop = episode_metrics(DETOUR, REF, False, euclid_to(GOAL))
    assert no_stop.success == 0 and no_stop.spl == 0 and no_stop.sdtw == 0 and no_stop.oracle_success == 1
    far_goal = np.array([6.0, 0, 0])  # the whole path stays >= 4 m away
    far = episode_metrics(DETOUR, REF, True, euclid_to(far_goal))
    assert far.ne == pytest.approx(4.0) and far.success == 0 and far.oracle_success == 0


def test_oracle_success_when_passing_the_goal():
    path = xz((0, 0), (5, 0), (10, 0))
    m = episode_metrics(path, xz((0, 0), (5, 0)), True, euclid_to(np.array([5.0, 0, 0])))
    assert m.oracle_success == 1 and m.success == 0 and m.ne == pytest.approx(5.0)


def test_success_distance_boundary_is_strict():
    path = xz((0, 0), (1, 0))
    m = episode_metrics(path, path, True, euclid_to(np.array([4.0, 0, 0])))
    assert m.ne == 3.0 and m.success == 0  # success needs NE < 3.0


def test_standing_still_duplicates_do_not_change_ndtw():
    stuttered = xz((0, 0), (0, 0), (0, 1), (0, 1), (0, 1), (1, 1), (2, 1), (2, 0), (2, 0))
    assert ndtw(stuttered, REF) == pytest.approx(ndtw(DETOUR, REF))
    assert path_length(stuttered) == pytest.approx(4.0)


def test_unreachable_goal_is_flagged_not_raised():
    m = episode_metrics(DETOUR, REF, True, lambda p: np.full(len(p), np.inf))
    assert not m.reachable and m.ne == np.inf and m.success == 0 and m.spl == 0
    assert np.isfinite(m.ndtw)


def test_zero_length_episode_at_goal():
    m = episode_metrics(xz((2, 0)), xz((2, 0)), True, euclid_to(GOAL))
    assert m.spl == 1.0 and m.ndtw == 1.0


@pytest.mark.parametrize(
    "path, geo, message",
    [
        (np.zeros((0, 3)), None, "path must be a non-empty"),
        (np.full((2, 3), np.nan), None, "NaN or inf"),
        (DETOUR, lambda p: np.zeros(2), "one distance per point"),
        (DETOUR, lambda p: -np.ones(len(p)), "NaN or negative"),
    ],
)
def test_bad_metric_inputs(path, geo, message):
    with pytest.raises(ValueError, match=message):
        episode_metrics(path, REF, True, geo or euclid_to(GOAL))


def test_fastdtw_is_vlnce_s_approximation_never_above_exact():
    from g2p.metrics import dtw, fast_dtw, ndtw

    rng = np.random.default_rng(3)
    for _ in range(20):
        a = np.cumsum(rng.normal(size=(int(rng.integers(5, 40)), 3)) * [1, 0, 1], axis=0)
        b = np.cumsum(rng.normal(size=(int(rng.integers(5, 40)), 3)) * [1, 0, 1], axis=0)
        assert fast_dtw(a, b) >= dtw(a, b) - 1e-9  # an approximation of the minimum: never below it
        assert ndtw(a, b, method="fastdtw") <= ndtw(a, b) + 1e-12
    line = np.stack([np.arange(4.0), np.zeros(4), np.zeros(4)], 1)
    assert fast_dtw(line, line) == 0.0 and ndtw(line, line, method="fastdtw") == 1.0
    with pytest.raises(ValueError, match="unknown DTW method 'fast'"):
        ndtw(line, line, method="fast")


def test_rows_scored_differently_are_not_comparable():
    from g2p.provenance import comparability, describe_difference

    a = {"dataset": "rxr_ce", "split": "val_unseen", "languages": ["en-US"], "dtw": "exact", "sim": {"follower": "native"}}
    b = {**a, "dtw": "fastdtw", "languages": None, "sim": {"follower": "vlnce_compat"}}
    assert comparability(a) != comparability(b)
    assert describe_difference(a, b) == ("dtw: 'exact' vs 'fastdtw', languages: ['en-US'] vs None, "
                                         "sim.follower: 'native' vs 'vlnce_compat'")


def test_a_checkpoint_is_hashed_once_then_again_only_where_a_file_changed(tmp_path, monkeypatch):
    import hashlib
    from pathlib import Path

    from g2p import provenance

    ckpt = tmp_path / "model"
    ckpt.mkdir()
    (ckpt / "model.safetensors").write_bytes(b"weights")
    (ckpt / "config.json").write_text("{}")
    hashed = []
    real = provenance.sha256_file
    monkeypatch.setattr(provenance, "sha256_file", lambda p: hashed.append(Path(p).name) or real(p))
    first = provenance.checkpoint_identity(ckpt)
    expected = hashlib.sha256(b"".join(hashlib.sha256(b).hexdigest().encode() for b in (b"weights", b"{}"))).hexdigest()
    assert first["sha256"] == expected and hashed == ["model.safetensors", "config.json"]
    assert provenance.checkpoint_identity(ckpt) == first and len(hashed) == 2  # read from sha256.json
    (ckpt / "config.json").write_text('{"a": 1}')
    changed = provenance.checkpoint_identity(ckpt)
    assert hashed[2:] == ["config.json"] and changed["sha256"] != first["sha256"]
    assert changed["sha256"] == hashlib.sha256(b"".join(
        hashlib.sha256(b).hexdigest().encode() for b in (b"weights", b'{"a": 1}'))).hexdigest()
    (ckpt / provenance.HASHES).write_text("not json")  # a damaged cache is recomputed, never trusted
    assert provenance.checkpoint_identity(ckpt) == changed and len(hashed) == 5
    (ckpt / provenance.HASHES).unlink()

    def read_only(path, write):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(provenance, "atomic_write", read_only)  # a shared checkpoint folder one cannot write to
    assert provenance.checkpoint_identity(ckpt) == changed and len(hashed) == 7


def test_a_stage_without_torch_records_the_cpu_without_importing_torch():
    import subprocess
    import sys

    code = ("import sys; from g2p.provenance import environment; e = environment(); "
            "print(e['device']['kind'], 'torch' in sys.modules, 'cpu_isa' in e['device'], bool(e['device']['cpu']))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["cpu", "False", "False", "True"]


def test_a_stage_with_torch_records_the_instruction_set_its_cpu_kernels_dispatch_to():
    """The same seed trains to other weights on another instruction set (section 36), so the record says which
    (one of torch.backends.cpu.get_cpu_capability's values)."""
    import torch

    from g2p.provenance import environment

    device = environment()["device"]
    assert device["cpu_isa"] == torch.backends.cpu.get_cpu_capability()
    assert device["cpu_isa"] in {"DEFAULT", "VSX", "Z VECTOR", "NO AVX", "AVX2", "AVX512", "SVE256"}
