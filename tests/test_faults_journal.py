"""Nothing lost, whatever happens to a run directory: a second process on it, a journal holding lines that are
not this run's (another run's, garbage, torn), a full disk or a folder that cannot be written.  Every case ends
in the completed run or in one sentence (exit 2), never a traceback, and nothing already recorded is lost.

One 3-attempt oracle run is made once; each case copies it, spoils the copy and runs the same command again,
which redoes only what the spoiling took away (an attempt of primitives costs about 0.3 s)."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from graspsim.atomic import LOCK_FILE, FolderHeldError, WriteError, hold, replacing, write_text
from graspsim.cli import main
from graspsim.protocol.request import RunRequest
from graspsim.protocol.runner import PendingAttempts, run_protocol
from graspsim.records import REFUSED_FILE, read_journal, scan_journal

ATTEMPTS, SEED = 3, 3
RUN = ["run", "--policy", "oracle", "--objects", "primitives", "--seed", str(SEED), "--quiet"]


def _argv(out: Path, attempts: int = ATTEMPTS) -> list[str]:
    return [*RUN, "--attempts", str(attempts), "--out", str(out)]


def _untimed(out: Path) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k != "timings"} for _, r in sorted(read_journal(out / "attempts.jsonl").items())
    ]


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """The command's exit code and its stderr lines (the run directory's line left out)."""
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    return code, [line for line in err.splitlines() if line.strip() and not line.startswith("run directory ")]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "run"
    assert main(_argv(out)) == 0
    return out


@pytest.fixture
def copy(reference: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(reference, out)
    return out


def _lines(run: Path) -> list[bytes]:
    return (run / "attempts.jsonl").read_bytes().splitlines()


def _line(record: dict) -> bytes:
    return json.dumps(record).encode()


def _edited(line: bytes, **changes: object) -> bytes:
    record = json.loads(line)
    for key, value in changes.items():
        if key.startswith("scenario_"):
            record["scenario"][key.removeprefix("scenario_")] = value
        else:
            record[key] = value
    return _line(record)


# each case: the journal made from the reference's three lines (L), the refused line's number and a word of its
# warning.  Most add the line beside the run's own (nothing to redo: about 0.1 s); those that replace a record
# redo its attempt and are in the slow tier but for the one the fault trial found first (another run's line).
SLOW = pytest.mark.slow  # the spoiled record's attempt runs again
CASES = {
    "another seed, in place of a record": (lambda L: [L[0], _edited(L[1], seed=5), L[2]], 2, "seed 5"),
    "another robot": (lambda L: [*L, _edited(L[2], scenario_robot="kinova")], 4, "robot 'kinova'"),
    "another object set": (lambda L: [L[0], _edited(L[0], scenario_target="mug_7"), L[1], L[2]], 2, "'mug_7'"),
    "index -1": (lambda L: [*L, _edited(L[0], index=-1)], 4, "index -1"),
    "index past the run": (lambda L: [*L, _edited(L[0], index=ATTEMPTS)], 4, f"index {ATTEMPTS}"),
    "index not a number": (lambda L: [L[0], _edited(L[1], index="1"), L[1], L[2]], 2, "not an integer"),
    "unknown outcome": (lambda L: [*L, _edited(L[2], outcome={"category": "won"})], 4, "'won'"),
    "a duplicate": (lambda L: [L[0], L[1], _edited(L[0], error="pasted"), L[2]], 3, "already recorded on line 1"),
    "a JSON list": (lambda L: [L[0], b"[1, 2]", L[1], L[2]], 2, "a JSON list"),
    "an empty object": (lambda L: [L[0], L[1], b"{}", L[2]], 3, "no 'index'"),
    "invalid UTF-8": (lambda L: [L[0], b"\xff\xfe\x00 not text", L[1], L[2]], 2, "not UTF-8"),
    "garbage mid-file": (lambda L: [L[0], b"<<garbage>>", L[1], L[2]], 2, "not valid JSON"),
    "a record cut mid-file, in place of it": (lambda L: [L[0], L[1][:200], L[2]], 2, "not valid JSON"),
}
SLOW_CASES = {"a record cut mid-file, in place of it"}


@pytest.mark.parametrize("case", [pytest.param(c, marks=SLOW) if c in SLOW_CASES else c for c in CASES])
def test_a_line_that_is_not_this_runs_is_named_set_aside_and_never_counted(case, reference, copy, capsys):
    spoil, number, word = CASES[case]
    lines = spoil(_lines(reference))
    (copy / "attempts.jsonl").write_bytes(b"".join(line + b"\n" for line in lines))
    code, err = _run(_argv(copy), capsys)
    assert code == 0 and len(err) == 1, err
    assert f"{copy / 'attempts.jsonl'}:{number}: " in err[0] and word in err[0] and REFUSED_FILE in err[0], err
    assert _untimed(copy) == _untimed(reference)  # the run completed, as an untouched one: no more, no fewer
    assert json.loads((copy / "summary.json").read_text())["attempts"] == ATTEMPTS
    assert (copy / REFUSED_FILE).read_bytes() == lines[number - 1] + b"\n"  # kept aside byte for byte
    recorded = [line for k, line in enumerate(lines, 1) if k != number and line in _lines(reference)]
    assert [line for line in _lines(copy) if line in recorded] == recorded  # every record kept as it was


@SLOW  # the torn attempt runs again
def test_a_torn_last_line_is_redone_without_a_word(reference, copy, capsys):
    lines = _lines(reference)
    (copy / "attempts.jsonl").write_bytes(lines[0] + b"\n" + lines[1] + b"\n" + lines[2][:80])  # killed mid-write
    code, err = _run(_argv(copy), capsys)
    assert (code, err) == (0, [])
    assert _untimed(copy) == _untimed(reference) and not (copy / REFUSED_FILE).exists()
    assert _lines(copy)[:2] == lines[:2]


def test_lines_of_one_kind_share_one_warning_and_a_clean_journal_is_not_rewritten(reference, copy, capsys):
    lines = _lines(reference)
    spoiled = [lines[0], b"[]", lines[1], b"[3]", lines[2], b"[4]"]
    (copy / "attempts.jsonl").write_bytes(b"".join(line + b"\n" for line in spoiled))
    code, err = _run(_argv(copy), capsys)
    assert code == 0 and len(err) == 1 and "attempts.jsonl:2:" in err[0] and "2 more such lines: 4, 6" in err[0]
    assert _lines(copy) == lines and (copy / REFUSED_FILE).read_bytes() == b"[]\n[3]\n[4]\n"
    before = os.stat(copy / "attempts.jsonl").st_ino
    assert _run(_argv(copy), capsys) == (0, [])
    assert os.stat(copy / "attempts.jsonl").st_ino == before  # nothing to drop: the journal left as it is


def test_scan_reads_any_bytes_and_says_where(tmp_path):
    journal = tmp_path / "attempts.jsonl"
    journal.write_bytes(b'{"index": 0}\n\xc3\x28\n[\n' + b"[" * 100_000 + b"\n" + b'{"index": 1, "outcome"')
    scan = scan_journal(journal)
    assert [(r.line, r.kind) for r in scan.refused] == [(1, "outcome"), (2, "text"), (3, "json"), (4, "json")]
    assert scan.torn and not scan.records and not scan.clean


# ---- one process per run directory --------------------------------------------------------------------------------


HOLDER = """import sys, time
from graspsim.atomic import hold
with hold(sys.argv[1]):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_held_run_directory_is_refused_naming_the_holder_and_a_killed_holders_lock_taken_over(copy, capsys):
    summary = (copy / "summary.json").read_bytes()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(copy)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        code, err = _run(_argv(copy), capsys)
        assert code == 2 and len(err) == 1, err
        assert f"run directory {copy} is in use by pid {holder.pid} since " in err[0] and "another --out" in err[0]
        assert (copy / "summary.json").read_bytes() == summary  # nothing touched
    finally:
        holder.kill()  # kill -9: the OS drops its lock, the lock file stays
        holder.wait()
    assert (copy / LOCK_FILE).exists()
    code, err = _run(_argv(copy), capsys)
    assert (code, err) == (0, [])
    assert (copy / "summary.json").read_bytes() != summary  # written again by this run
    assert not (copy / LOCK_FILE).read_bytes()  # released: no holder named


def test_a_held_sweep_directory_is_refused_and_a_lock_is_per_folder(tmp_path, capsys):
    out = tmp_path / "sweep"
    with hold(out, "sweep directory"):
        argv = ["sweep", "--policy", "oracle", "--lights", "normal", "--objects", "primitives", "--attempts", "1"]
        code, err = _run([*argv, "--quiet", "--out", str(out)], capsys)
        assert code == 2 and len(err) == 1 and f"sweep directory {out} is in use by pid {os.getpid()}" in err[0]
        with pytest.raises(FolderHeldError), hold(out):  # held twice, even by one process: refused
            pass
        with hold(out / "cell"):  # a folder below is another lock: a sweep holds its cells' runs this way
            pass
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE, "cell"]  # the refused sweep wrote nothing


def test_a_file_system_without_locks_runs_unlocked_with_a_note(copy, capsys, monkeypatch):
    import fcntl

    def no_locks(fd: int, operation: int) -> None:
        raise OSError(errno.ENOLCK, os.strerror(errno.ENOLCK))

    monkeypatch.setattr(fcntl, "flock", no_locks)
    code, err = _run(_argv(copy), capsys)
    assert code == 0 and len(err) == 1 and f"run directory {copy} cannot be locked here (No locks available)" in err[0]


# ---- full disks and folders that cannot be written ------------------------------------------------------------------


def _full_disk(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """Writing a file called `name` fills the disk half way through the write."""
    real = Path.write_bytes

    def write_bytes(self: Path, data: bytes) -> int:
        if self.name.endswith(name):
            real(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", write_bytes)


@pytest.mark.parametrize("name", ["run.json", "summary.json"])
def test_a_full_disk_leaves_the_old_file_whole_and_the_run_resumes(name, reference, copy, capsys, monkeypatch):
    old = (copy / name).read_bytes()
    _full_disk(monkeypatch, name)
    code, err = _run(_argv(copy), capsys)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f"graspsim: error: could not write {copy / name}: No space left on device;"), err
    assert (copy / name).read_bytes() == old and json.loads(old)  # the old file, whole
    assert _lines(copy) == _lines(reference)
    assert sorted(p.name for p in copy.iterdir() if p.name.startswith(".tmp-")) == []  # no half file left
    monkeypatch.undo()
    assert _run(_argv(copy), capsys) == (0, [])


@SLOW  # two attempts
def test_a_full_disk_while_appending_keeps_the_journal_and_the_run_resumes(reference, copy, capsys, monkeypatch):
    lines = _lines(reference)
    (copy / "attempts.jsonl").write_bytes(lines[0] + b"\n" + lines[1] + b"\n")
    real = os.write

    def write(fd: int, data: bytes) -> int:
        if bytes(data).startswith(b'{"index": 2'):
            real(fd, bytes(data)[:100])  # the disk fills mid-record
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)
    code, err = _run(_argv(copy), capsys)
    assert code == 2 and len(err) == 1, err
    assert f"could not append to {copy / 'attempts.jsonl'}: No space left on device" in err[0] and "resume" in err[0]
    assert _lines(copy)[:2] == lines[:2]  # the attempts recorded before, kept
    monkeypatch.undo()
    assert _run(_argv(copy), capsys) == (0, [])  # the torn record is redone without a word
    assert _untimed(copy) == _untimed(reference)


def test_a_folder_that_cannot_be_written_is_one_sentence(copy, tmp_path, capsys, monkeypatch):
    request = RunRequest.from_identity(json.loads((copy / "run.json").read_text()))
    with pytest.raises(WriteError, match=r"could not write .*file/run/\.lock: Not a directory"):
        (tmp_path / "file").write_text("")
        run_protocol(request, tmp_path / "file" / "run")
    real = os.open

    def read_only(path: str | Path, flags: int, *args: int) -> int:
        if Path(path).name == LOCK_FILE:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return real(path, flags, *args)

    monkeypatch.setattr(os, "open", read_only)
    code, err = _run(_argv(copy), capsys)
    assert code == 2 and err == [f"graspsim: error: could not write {copy / LOCK_FILE}: Read-only file system"]


def test_replacing_leaves_the_old_file_on_any_failure(tmp_path):
    path = write_text(tmp_path / "f.json", "old")
    with pytest.raises(RuntimeError), replacing(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


# ---- pending attempts, made lazily ----------------------------------------------------------------------------------


def test_pending_attempts_are_made_one_at_a_time():
    pending = PendingAttempts(10**12, {0, 2})
    assert len(pending) == 10**12 - 2 and bool(pending) and 1 in pending and 2 not in pending
    first = iter(pending)
    assert [next(first) for _ in range(3)] == [1, 3, 4]
    assert next(reversed(pending)) == 10**12 - 1
    assert not PendingAttempts(2, {0, 1})


class Recording:
    """A backend that runs nothing, keeping what it was asked for."""

    def map(self, request, indices):
        self.indices = indices
        return iter(())


def test_the_runner_hands_a_backend_its_attempts_lazily(copy):
    (copy / "attempts.jsonl").write_bytes(_lines(copy)[0] + b"\n")
    request = RunRequest.from_identity(json.loads((copy / "run.json").read_text()))
    backend = Recording()
    summary = run_protocol(request, copy, backend=backend)
    assert not isinstance(backend.indices, list) and list(backend.indices) == [1, 2]
    assert summary["attempts"] == 1
