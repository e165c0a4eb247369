"""The CLI contract: the documented forms work, bad input gives one line."""
from __future__ import annotations

import contextlib
import os
import re
import subprocess

import pytest

from baselines.engine import available
from dgem import scene
from dgem.runfolder import RunFolder

from .console import DGEM, as_from_a_terminal

def _dgem(*args, cwd=None):
    return subprocess.run([*DGEM, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env=os.environ | {"PYTHONWARNINGS": "ignore"})


class _Completed:
    """What :func:`_cli` returns, shaped like subprocess.CompletedProcess."""

    def __init__(self, result):
        self.returncode = result.exit_code
        self.stdout = result.stdout
        self.stderr = result.stderr
        if result.exception is not None and not isinstance(result.exception, SystemExit):
            import traceback

            self.stderr += "Traceback:\n" + "".join(traceback.format_exception(result.exception))


def _cli(*args):
    """``dgem ARGS`` in this process (no interpreter start-up, seconds per
    call saved): for input errors, which the command refuses before any work.
    The console script itself (harness.entry) is exercised through :func:`_dgem`."""
    from click.testing import CliRunner

    from harness.cli import main

    return _Completed(CliRunner().invoke(main, list(map(str, args))))


def test_scene_paper_and_run(tmp_path):
    p = _dgem("scene", "paper-A", "--packing", 0.55, "--rate", 5, "--strain", 0.2, "--seed", 2, "--law", "lammps")
    assert p.returncode == 0, p.stderr
    cell = scene.loads(p.stdout)
    assert cell.law == "lammps" and dict(cell.build)["seed"] == 2 and abs(cell.packing - 0.55) < 1e-12
    f = tmp_path / "a.toml"
    f.write_text(p.stdout)
    r = _dgem("run", f, "--method", "verlet", "--dt", 5e-6, "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    meta = RunFolder(tmp_path / "out").meta()
    assert meta["dt"] == 5e-6 and meta["method"] == "verlet" and meta["law"] == "lammps"
    r = _dgem("run", f, "--method", "dgem-picard", "--tol", 1e-6, "--out", tmp_path / "dg", "-q")
    assert r.returncode == 0 and r.stdout == ""
    r = _dgem("run", f, "--method", "dgem-picard", "--tol", 1e-6, "--out", tmp_path / "dg")
    assert r.returncode == 0 and "reused the finished run with the same key" in r.stdout
    assert RunFolder(tmp_path / "dg").meta()["params"] == {"tol": 1e-6, "max_iter": 100}
    # a backend variant by the name dgem compare --backends gives it: its solver, on a scene of its law
    r = _dgem("run", f, "--method", "verlet-lammps", "--out", tmp_path / "vl", "-q")
    assert r.returncode == 0, r.stderr
    assert RunFolder(tmp_path / "vl").meta()["method"] == "verlet"


def test_run_takes_a_backend_variants_parameters_unless_a_flag_gives_one(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text(_cli("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--strain", 0.02).stdout)
    r = _cli("run", f, "--method", "dgem-picard-1e-4", "--max-iter", 7, "--out", tmp_path / "o", "-q")
    assert r.returncode == 0, r.stderr
    meta = RunFolder(tmp_path / "o").meta()
    assert meta["method"] == "dgem-picard" and meta["params"] == {"tol": 1e-4, "max_iter": 7}
    r = _cli("run", f, "--method", "dgem-picard-1e-4", "--tol", 1e-3, "--out", tmp_path / "p", "-q")
    assert r.returncode == 0 and RunFolder(tmp_path / "p").meta()["params"]["tol"] == 1e-3


def test_scene_paper_b_and_two_discs():
    p = _dgem("scene", "paper-B", "--packing", 0.7, "--rate", 40)
    assert p.returncode == 0, p.stderr
    assert scene.loads(p.stdout).particles.n == 207 + 28
    p = _dgem("scene", "two-discs", "--d1", 0.006, "--d2", 0.01, "--speed", 1, "--angle", 30, "--spin1", 5,
              "--spin2", -3, "--friction-deg", 20, "--law", "liggghts")
    assert p.returncode == 0, p.stderr
    cell = scene.loads(p.stdout)
    assert cell.particles.omega == (5.0, -3.0) and cell.material.friction_deg == 20.0 and cell.run.stop_at_separation


def test_scene_scaled():
    """The bench's scaled Model B cells, from the command line: Model B's four
    sizes in its proportions (48:40:72:47 of 207) at the requested packing."""
    p = _dgem("scene", "scaled", "--n", 414, "--packing", 0.6, "--rate", 10, "--strain", 0.1, "--seed", 3)
    assert p.returncode == 0, p.stderr
    cell = scene.loads(p.stdout)
    inner = [d for d, w in zip(cell.particles.d, cell.particles.wall) if w == 0]
    assert len(inner) == 414 and abs(cell.packing - 0.6) < 1e-12
    assert sorted({d: inner.count(d) for d in inner}.items()) == [(0.006, 96), (0.008, 80), (0.01, 144),
                                                                  (0.014, 94)]
    p = _dgem("scene", "scaled", "--n", 5, "--packing", 0.6, "--rate", 10)
    assert p.returncode == 2 and "--n = 5: must be an integer in [10, 1000000]" in p.stderr


@pytest.mark.parametrize("args,message", [
    (("scene", "paper-A", "--packing", 0.9, "--rate", 1), "error: --packing = 0.9: must be in (0, 0.8]"),
    (("scene", "paper-A", "--packing", 0.5, "--rate", -1), "error: --rate = -1.0: must be > 0"),
    (("scene", "two-discs", "--d1", 0.006, "--d2", 0.006, "--speed", 1, "--angle", 95),
     "error: --angle = 95.0: must be in [0, 90) degrees"),
    (("scene", "two-discs", "--d1", 0.006, "--d2", 0.006, "--speed", 1, "--angle", 0, "--friction-deg", 90),
     "error: invalid scene:\n  --friction-deg = 90.0: must be in [0, 90)"),
])
def test_bad_scene_arguments(args, message):
    p = _cli(*args)
    assert p.returncode == 2
    assert p.stderr.startswith(message), p.stderr
    assert "Traceback" not in p.stderr


def test_bad_run_input(tmp_path):
    good = _cli("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--strain", 0.1).stdout
    f = tmp_path / "a.toml"
    f.write_text(good)
    cases = [
        (("run", f, "--method", "euler", "--out", tmp_path / "o"), "--method = 'euler': unknown (allowed: dgem, verlet, lammps, liggghts, verlet-lammps,"),
        # a solver's old name is refused with its new one, never run as something else
        (("run", f, "--method", "dgem-newton", "--out", tmp_path / "o"), "--method = 'dgem-newton': renamed, now 'dgem'"),
        (("run", f, "--method", "verlet-lammps", "--out", tmp_path / "o"),
         "--method = 'verlet-lammps': runs the lammps law, the scene's is kishino (set the scene's law, or use "
         "--method verlet)"),
        (("run", f, "--method", "verlet", "--tol", 1e-6, "--out", tmp_path / "o"),
         "--tol: not a parameter of verlet (its parameters: none)"),
        (("run", f, "--method", "dgem-picard", "--max-iter", 0, "--out", tmp_path / "o"),
         "--max-iter = 0: must be an integer in [1, 2147483647]"),
        # 2^63 - 1 used to pass, and wrapped to one iteration per step in the kernel
        (("run", f, "--method", "dgem", "--max-iter", 2**63 - 1, "--out", tmp_path / "o"),
         "--max-iter = 9223372036854775807: must be an integer in [1, 2147483647]"),
        (("run", f, "--method", "dgem", "--max-matvec", 2**31, "--out", tmp_path / "o"),
         "--max-matvec = 2147483648: must be an integer in [1, 2147483647]"),
        (("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--seed", 10**20),
         "--seed = 100000000000000000000: must be an integer in [0, 9223372036854775807]"),
        (("scene", "scaled", "--n", 10**20, "--packing", 0.5, "--rate", 10),
         "--n = 100000000000000000000: must be an integer in [10, 1000000]"),
        (("compare", "--workers", 10**5, "--runs", tmp_path / "r", "--reports", tmp_path / "rep"),
         "--workers = 100000: must be an integer in [0, 1024]"),
        (("fuzz", "--examples", 10**22), "is not in the range 0<=x<=2147483647"),
        (("run", f, "--method", "dgem", "--tol", 2, "--out", tmp_path / "o"), "--tol = 2.0: must be in (0, 1)"),
        (("run", f, "--method", "verlet", "--out", "/proc/dgem-nope/o"), "error: /proc/dgem-nope"),
        (("run", f, "--method", "verlet", "--dt", 1e-4, "--out", tmp_path / "o"), "above the verlet stability estimate"),
        (("run", tmp_path / "none.toml", "--method", "verlet", "--out", tmp_path / "o"), "cannot read"),
        (("run", f, "--method", "verlet", "--until-ci", 1.5, "--out", tmp_path / "o"),
         "--until-ci = 1.5: must be in [0, 1)"),
        (("run", f, "--method", "lammps", "--until-ci", 0.02, "--out", tmp_path / "o"),
         "lammps: run.until_ci = 0.02: an engine runs the whole length"),
        (("compare", "--until-ci", -1, "--runs", tmp_path / "r", "--reports", tmp_path / "rep"),
         "--until-ci = -1.0: must be in [0, 1)"),
    ]
    bad = tmp_path / "bad.toml"
    bad.write_text(good.replace("kn = 50000.0", "kn = -5.0"))
    cases.append((("run", bad, "--method", "dgem", "--out", tmp_path / "o"), "material.kn = -5.0: must be a finite number > 0"))
    typed = tmp_path / "typed.toml"  # the same field from a scene file keeps its name
    typed.write_text(good.replace("until_ci = 0.0", "until_ci = 1.5"))
    cases.append((("run", typed, "--method", "verlet", "--out", tmp_path / "o"), "run.until_ci = 1.5: must be in"))
    broken = tmp_path / "broken.toml"
    broken.write_text(good[:200] + "\n[[[")
    cases.append((("run", broken, "--method", "dgem", "--out", tmp_path / "o"), "malformed TOML"))
    deep = tmp_path / "deep.toml"  # tomllib recurses per level: a RecursionError traceback
    deep.write_text("a = " + "[" * 1000 + "]" * 1000 + "\n")
    cases.append((("run", deep, "--method", "dgem", "--out", tmp_path / "o"), "malformed TOML: arrays or tables "
                   "nested too deep"))
    # the smallest float dt: an OverflowError traceback; a strain of 1e30: 1e34 steps started
    cases.append((("run", f, "--method", "verlet", "--dt", 5e-324, "--out", tmp_path / "o"),
                  "would take inf steps, above the limit of 1e+09"))
    cases.append((("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--strain", 1e30),
                  "--strain = 1e+30: takes 1e+34 steps of run.dt = 1e-05 s, above the limit of 1e+09"))
    endless = tmp_path / "endless.toml"  # the same length in a scene file: one rule
    endless.write_text(good.replace("\nstrain = 0.1\n", "\nstrain = 1e30\n"))
    cases.append((("run", endless, "--method", "verlet", "--out", tmp_path / "o"),
                  "run.strain = 1e+30: takes 1e+34 steps of run.dt = 1e-05 s, above the limit of 1e+09"))
    for args, message in cases:
        p = _cli(*args)
        assert p.returncode == 2, (args, p.stderr)
        assert message in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "o" / "series.csv").exists()


def test_unstable_run_exit_status(tmp_path):
    good = _dgem("scene", "paper-A", "--packing", 0.6, "--rate", 10, "--strain", 0.2).stdout
    f = tmp_path / "a.toml"
    f.write_text(good)
    p = _dgem("run", f, "--method", "verlet", "--dt", 1.5e-4, "--allow-unstable-dt", "--out", tmp_path / "o")
    assert p.returncode == 3, p.stderr
    assert "error: run unstable at step" in p.stderr and "Traceback" not in p.stderr
    assert (tmp_path / "o" / "last_good_state.csv").exists()


@pytest.mark.parametrize("study", ["bench", "stress"])
def test_unknown_study_profile_is_refused_before_any_work(tmp_path, study):
    p = _dgem(study, "--profile", "huge", "--out", tmp_path / "o")
    assert p.returncode == 2 and p.stderr.startswith(f"error: --profile = 'huge': unknown {study} profile")
    assert "Traceback" not in p.stderr and not (tmp_path / "o").exists()


def test_fuzz_command_runs_fresh_examples():
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "harness", "fuzz", "--examples", "3", "--differential", "2",
                        "--tamper", "4"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "3 fresh random scenes per native method, 2 per engine against native Verlet, 4 random edits" in p.stdout
    # test_fuzz's two native methods, test_differential's installed engines, test_tamper's natives and engines
    # and its campaign cache
    engines = sum(available(name) for name in ("lammps", "liggghts"))
    assert re.search(rf"\b{5 + 2 * engines} passed", p.stdout), p.stdout
    bad = subprocess.run([sys.executable, "-m", "harness", "fuzz", "--examples", "0", "--differential", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "nothing to run" in bad.stderr and "Traceback" not in bad.stderr


def test_help_shows_percent_signs_as_typed():
    """Click prints help text as written: a doubled %% would reach the user."""
    from click.testing import CliRunner

    from harness.cli import main

    for command in ("run", "compare"):
        res = CliRunner().invoke(main, [command, "--help"], terminal_width=200)
        assert res.exit_code == 0 and "95% CI" in res.output and "%%" not in res.output, res.output


@pytest.mark.skipif(not available("liggghts"), reason="LIGGGHTS is not installed on this machine")
@pytest.mark.parametrize("signum", ["SIGINT", "SIGTERM"])
def test_an_interrupted_engine_run_says_nothing_is_kept(tmp_path, signum):
    """An engine run has no checkpoint: a signal gives exit 130 and one line,
    as a native run's does (it said "Aborted!" and exit 1, or nothing and 143),
    the engine is stopped, and no finished run is left to be served."""
    import signal
    import time

    good = _dgem("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--strain", 50).stdout
    (tmp_path / "a.toml").write_text(good)
    p = subprocess.Popen([*DGEM, "run", str(tmp_path / "a.toml"), "--method", "liggghts", "--out",
                          str(tmp_path / "o"), "-q"], stderr=subprocess.PIPE, text=True,
                         preexec_fn=as_from_a_terminal)
    deadline = time.time() + 60
    while not (tmp_path / "o" / "engine").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    p.send_signal(getattr(signal, signum))
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert err.startswith(f"error: interrupted ({signum}): nothing of this run is kept") and len(err.splitlines()) == 1
    assert not (tmp_path / "o" / "meta.json").exists()
    time.sleep(0.5)
    ps = subprocess.run(["pgrep", "-f", str(tmp_path / "o")], capture_output=True, text=True)
    assert ps.stdout.strip() == "", "the engine outlived the interrupted run"


def test_scene_output_keeps_special_files(tmp_path):
    """`dgem scene -o` writes a stream directly and a symlink's target, and
    refuses what it cannot write; renaming a temporary file over them made
    regular files of devices, FIFOs and links."""
    import stat
    import threading

    from click.testing import CliRunner

    from harness.cli import main

    expected = _dgem("scene", "paper-A", "--packing", 0.5, "--rate", 10).stdout
    args = ["scene", "paper-A", "--packing", "0.5", "--rate", "10", "-o"]

    def emit(target):
        return CliRunner().invoke(main, [*args, str(target)])

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    res = emit(fifo)
    reader.join(30)
    assert res.exit_code == 0 and got == [expected] and stat.S_ISFIFO(os.lstat(fifo).st_mode)

    # /dev/stdout on a pipe: a link to /proc/self/fd/1, whose target ("pipe:[N]") no path names
    assert _dgem(*args, "/dev/stdout").stdout == expected

    (tmp_path / "link").symlink_to("real.toml")
    assert emit(tmp_path / "link").exit_code == 0
    assert (tmp_path / "link").is_symlink() and (tmp_path / "real.toml").read_text() == expected

    res = emit(tmp_path)
    assert res.exit_code == 2 and "is a directory" in res.output
    for name, minor, code, message in (("null", 3, 0, ""), ("full", 7, 5, "full: No space left on device")):
        node = tmp_path / name  # a private copy of /dev/null and /dev/full: a bug here harms only the copy
        try:
            os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, minor))
        except PermissionError:
            continue
        res = emit(node)
        assert res.exit_code == code and message in res.output and stat.S_ISCHR(os.lstat(node).st_mode), res.output


def test_an_output_folder_that_is_a_file_is_refused_before_any_work(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text(_dgem("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--strain", 0.1).stdout)
    os.mkfifo(tmp_path / "fifo")
    for args, flag in ((("run", f, "--method", "verlet", "--out", tmp_path / "fifo"), "--out"),
                       (("compare", "--runs", tmp_path / "fifo"), "--runs"),
                       (("limit", "--packing", 0.55, "--out", tmp_path / "fifo"), "--out")):
        p = _dgem(*args)
        assert p.returncode == 2 and p.stderr == f"error: {flag} {tmp_path / 'fifo'}: exists and is not a directory\n"


def test_a_full_disk_has_its_own_exit_status_and_names_the_file(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text(_dgem("scene", "paper-A", "--packing", 0.5, "--rate", 10, "--strain", 2).stdout)
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(disk)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        p = _dgem("run", f, "--method", "verlet", "--out", disk / "run")
        with contextlib.suppress(OSError), open(disk / "filler", "wb") as fh:  # no byte left: the lock's pid fails
            while True:
                fh.write(b"\0" * 4096)
                fh.flush()
        none_left = _dgem("run", f, "--method", "verlet", "--out", disk / "run2")
    finally:
        subprocess.run(["umount", str(disk)], check=True)
    assert p.returncode == 5, p.stderr
    assert p.stderr.startswith(f"error: {disk / 'run'}/") and p.stderr.endswith(": No space left on device\n")
    assert none_left.returncode == 5 and none_left.stderr == f"error: {disk / 'run2'}/.lock: No space left on device\n"


@pytest.mark.parametrize("args, words", [
    (["pathwise", "--packing", "abc"], "'--packing': 'abc' is not a valid float"),
    (["run"], "Missing argument 'SCENE_FILE'"),
    (["run", "x.toml", "--bogus", "1"], "No such option '--bogus'"),
    (["nosuch"], "No such command 'nosuch'"),
    (["scene", "nosuch"], "No such command 'nosuch'"),
    (["scene", "paper-A", "--law", "hertz"], "'--law'"),
    (["limit"], "Missing option '--packing'"),
])
def test_click_s_own_usage_errors_are_one_line_too(args, words):
    """A value click itself refuses (not a number, no such option, a missing
    argument, no such command): one line and exit 2, as every input error,
    not click's usage block of four."""
    r = _cli(*args)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: ") and words in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr


def test_help_and_a_bare_group_still_show_the_usage():
    for args in (["--help"], ["scene"], ["run", "--help"]):
        r = _cli(*args)
        assert r.returncode in (0, 2) and "Usage: " in r.stdout + r.stderr and "error:" not in r.stderr, (args, r.stdout, r.stderr)
