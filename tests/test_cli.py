"""The command line: round trips against the Python API, bad input, help."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import sandlash
from sandlash import io
from sandlash.cli import main


def run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_then_estimate_gives_the_api_numbers(tmp_path, capsys, paper_sim):
    sim, est_csv = tmp_path / "sim.csv", tmp_path / "est.csv"
    code, out, _ = run(["simulate", "paper-sim", "--steps", "400", "--seed", "4", "--out", str(sim)], capsys)
    assert code == 0 and "400 steps" in out
    sc = paper_sim
    traj = sandlash.simulate(sc.system, sc.input.generate(400), seed=4, x0=sc.x0)
    data = io.read_data(sim, sc.system)
    np.testing.assert_array_equal(data.u, traj.u)
    np.testing.assert_array_equal(data.y, traj.y)
    np.testing.assert_array_equal(data.x, traj.x)
    np.testing.assert_array_equal(data.x_clean, traj.x_clean)

    for method in sandlash.PAPER_METHODS:
        code, out, _ = run(["estimate", "paper-sim", "--data", str(sim), "--method", method, "--out", str(est_csv)], capsys)
        assert code == 0
        api = sandlash.estimate(sc.system, traj.u, traj.y, method, x0=sc.prior_x0, P0=sc.prior_P0)
        header, cols = io.read_csv(est_csv)
        assert header[:2] == ["k", "t"] and header[-3:] == ["zone", "v", "updated"]
        for i, name in enumerate(["xhat1_1", "xhat1_2", "xhat2_1", "xhat2_2"]):
            np.testing.assert_array_equal(np.array(cols[name], dtype=float), api.x[:, i])
        for i, name in enumerate(["std1_1", "std1_2", "std2_1", "std2_2"]):
            np.testing.assert_array_equal(np.array(cols[name], dtype=float), api.std[:, i])
        np.testing.assert_array_equal(np.array(cols["zone"], dtype=int), api.zone)
        np.testing.assert_array_equal(np.array(cols["updated"], dtype=int), api.updated.astype(int))
        # the printed RMSE tables are the API's RMSE, to the printed 5 decimals
        for label, truth in (("actual", traj.x), ("clean", traj.x_clean)):
            block = out.split(f"RMSE against the {label} states")[1]
            row = next(line for line in block.splitlines() if line.startswith(method))
            printed = np.array([float(v) for v in row.split()[1:]])
            np.testing.assert_allclose(printed, sandlash.evaluate.rmse(api.x, truth, skip=1), atol=5e-6)


def test_missing_measurements_in_the_file(tmp_path, capsys, paper_sim):
    sim, est_csv = tmp_path / "sim.csv", tmp_path / "est.csv"
    assert run(["simulate", "paper-sim", "--steps", "50", "--out", str(sim)], capsys)[0] == 0
    lines = sim.read_text().splitlines()
    col = lines[0].split(",").index("y")
    for k in (3, 4, 10):  # data row k is line k + 2 (1-based), index k + 1
        cells = lines[k + 1].split(",")
        cells[col] = "" if k != 10 else "NaN"
        lines[k + 1] = ",".join(cells)
    sim.write_text("\n".join(lines) + "\n")
    assert run(["estimate", "paper-sim", "--data", str(sim), "--method", "skf", "--out", str(est_csv)], capsys)[0] == 0
    _, cols = io.read_csv(est_csv)
    updated = np.array(cols["updated"], dtype=int)
    assert updated[[3, 4, 10]].tolist() == [0, 0, 0] and updated[1:3].tolist() == [1, 1]


def test_estimate_plot_writes_a_png(tmp_path, capsys):
    sim, est_csv, png = tmp_path / "sim.csv", tmp_path / "est.csv", tmp_path / "est.png"
    assert run(["simulate", "paper-xaxis", "--steps", "300", "--out", str(sim)], capsys)[0] == 0
    code, out, _ = run(["estimate", "paper-xaxis", "--data", str(sim), "--method", "skf", "--out", str(est_csv),
                        "--plot", str(png)], capsys)
    assert code == 0 and f"wrote {png}" in out
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert png.read_bytes()[:4] == b"\x89PNG" and img.shape[0] >= 300 and img.shape[1] >= 500


def test_simulate_with_an_input_file(tmp_path, capsys, paper_xaxis):
    u_csv, sim = tmp_path / "u.csv", tmp_path / "sim.csv"
    u = np.linspace(-1, 1, 120)
    io.write_csv(u_csv, ["u", "comment"], [u, np.zeros(120)])
    assert run(["simulate", "paper-xaxis", "--input", str(u_csv), "--seed", "2", "--out", str(sim)], capsys)[0] == 0
    data = io.read_data(sim, paper_xaxis.system)
    np.testing.assert_array_equal(data.u, u)
    expect = sandlash.simulate(paper_xaxis.system, u, seed=2, x0=paper_xaxis.x0)
    np.testing.assert_array_equal(data.y, expect.y)


def test_info_toml_round_trips_and_loads_as_a_system(tmp_path, capsys, paper_xaxis):
    code, out, _ = run(["info", "paper-xaxis", "--toml"], capsys)
    assert code == 0
    path = tmp_path / "xaxis.toml"
    path.write_text(out)
    sc = io.load_scenario(path)
    assert sc.system == paper_xaxis.system
    np.testing.assert_array_equal(sc.u, paper_xaxis.u)
    code, out, _ = run(["info", str(path)], capsys)
    assert code == 0 and "A1 =" in out and "eta3 =" in out and "0.9895" in out
    # a file system drives simulate exactly as the named scenario does
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run(["simulate", str(path), "--steps", "100", "--out", str(a)], capsys)[0] == 0
    assert run(["simulate", "paper-xaxis", "--steps", "100", "--out", str(b)], capsys)[0] == 0
    assert a.read_text() == b.read_text()


def test_info_prints_the_paper_check_values(capsys):
    code, out, _ = run(["info", "paper-sim"], capsys)
    assert code == 0
    assert "0.288" in out and "0.36" in out and "-0.0072" in out and "0.027" in out


@pytest.mark.parametrize("case", ["missing_u", "non_numeric", "non_finite_u", "wrong_p", "unknown_system",
                                  "bad_toml_key", "steps_too_many", "missing_file"])
def test_bad_input_exits_2_with_one_line_and_no_file(tmp_path, capsys, case):
    out_csv = tmp_path / "out.csv"
    good = tmp_path / "good.csv"
    assert run(["simulate", "paper-sim", "--steps", "20", "--out", str(good)], capsys)[0] == 0
    text = good.read_text().splitlines()
    data = tmp_path / "data.csv"
    system = "paper-sim"
    if case == "missing_u":
        header = text[0].split(",")
        i = header.index("u")
        data.write_text("\n".join(",".join(c for j, c in enumerate(l.split(",")) if j != i) for l in text) + "\n")
        argv, expect = ["estimate", system, "--data", str(data), "--out", str(out_csv)], "'u'"
    elif case == "non_numeric":
        cells = text[5].split(",")
        cells[text[0].split(",").index("u")] = "abc"
        text[5] = ",".join(cells)
        data.write_text("\n".join(text) + "\n")
        argv, expect = ["estimate", system, "--data", str(data), "--out", str(out_csv)], "line 6"
    elif case == "non_finite_u":
        cells = text[3].split(",")
        cells[text[0].split(",").index("u")] = "inf"
        text[3] = ",".join(cells)
        data.write_text("\n".join(text) + "\n")
        argv, expect = ["estimate", system, "--data", str(data), "--out", str(out_csv)], "line 4"
    elif case == "wrong_p":
        two = tmp_path / "two.toml"
        toml = subprocess.run([sys.executable, "-m", "sandlash.cli", "info", "paper-sim", "--toml"],
                              capture_output=True, text=True, check=True).stdout
        two.write_text(toml.replace("C = [[0.3, 0.2]]", "C = [[0.3, 0.2], [1.0, 0.0]]"))
        argv, expect = ["estimate", str(two), "--data", str(good), "--out", str(out_csv)], "y_1"
    elif case == "unknown_system":
        argv, expect = ["simulate", "paper-simm", "--out", str(out_csv)], "unknown system 'paper-simm'"
    elif case == "bad_toml_key":
        bad = tmp_path / "bad.toml"
        toml = subprocess.run([sys.executable, "-m", "sandlash.cli", "info", "paper-sim", "--toml"],
                              capture_output=True, text=True, check=True).stdout
        bad.write_text(toml.replace("[backlash]", "[backlash]\nd3 = 0.5"))
        argv, expect = ["simulate", str(bad), "--out", str(out_csv)], "backlash.d3"
    elif case == "steps_too_many":
        u_csv = tmp_path / "u.csv"
        io.write_csv(u_csv, ["u"], [np.zeros(5)])
        argv, expect = ["simulate", system, "--input", str(u_csv), "--steps", "6", "--out", str(out_csv)], "only 5 rows"
    else:
        argv, expect = ["estimate", system, "--data", str(tmp_path / "nope.csv"), "--out", str(out_csv)], "nope.csv"
    code, out, err = run(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sandlash: error: ") and expect in lines[0], err
    assert not out_csv.exists()
    assert sorted(os.listdir(tmp_path)) == sorted(p.name for p in tmp_path.iterdir())  # no temp files left
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".") or p.suffix == ".tmp"]


def test_every_command_has_help():
    for argv in ([], ["simulate"], ["estimate"], ["reproduce"], ["info"]):
        res = subprocess.run([sys.executable, "-m", "sandlash.cli", *argv, "--help"], capture_output=True, text=True)
        assert res.returncode == 0 and "usage: sandlash" in res.stdout


def test_usage_errors_exit_2():
    res = subprocess.run([sys.executable, "-m", "sandlash.cli", "estimate", "paper-sim"], capture_output=True, text=True)
    assert res.returncode == 2 and "--data" in res.stderr


@pytest.mark.skipif(shutil.which("sandlash", path=os.path.dirname(sys.executable)) is None,
                    reason="entry point not installed in this environment")
def test_installed_entry_point():
    exe = shutil.which("sandlash", path=os.path.dirname(sys.executable))
    res = subprocess.run([exe, "info", "paper-sim"], capture_output=True, text=True)
    assert res.returncode == 0 and "paper-sim" in res.stdout


def test_an_output_folder_that_does_not_exist_leaves_nothing(tmp_path, capsys):
    sim, est_csv = tmp_path / "sim.csv", tmp_path / "est.csv"
    assert run(["simulate", "paper-sim", "--steps", "30", "--out", str(sim)], capsys)[0] == 0
    missing = tmp_path / "nodir" / "est.png"
    code, _, err = run(["estimate", "paper-sim", "--data", str(sim), "--out", str(est_csv), "--plot", str(missing)],
                       capsys)
    assert code == 2 and f"cannot write {missing}" in err and "does not exist" in err
    assert not est_csv.exists()
    code, _, err = run(["simulate", "paper-sim", "--out", str(tmp_path / "nodir" / "s.csv")], capsys)
    assert code == 2 and "nodir" in err and ".tmp" not in err


def test_atomic_write_names_the_target_when_it_cannot_start(tmp_path):
    target = tmp_path / "nodir" / "x.csv"
    with pytest.raises(OSError, match=f"cannot write {target}"):
        with io.atomic_write(target) as f:
            f.write("never")
