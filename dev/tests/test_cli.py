"""The command lines share their conventions (grader/cli.py): the program in the usage line,
-o/--out FILE for a file, --out-dir DIR for a folder, -p/--problems as a comma list, and old
spellings whose meaning changed stop with one line naming the new one."""
import pytest

from dev import gate, hostile
from grader.commands import grade, grade_all, make_autograder, make_starter

COMMANDS = {
    "python -m grader grade": grade.parse_args,
    "python -m grader grade-all": grade_all.main,
    "python -m grader make-starter": make_starter.main,
    "python -m grader make-autograder": make_autograder.main,
    "python dev/gate.py": gate.main,
    "python dev/hostile.py": hostile.main,
}


def _exit(main, argv, capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    out = capsys.readouterr()
    return exit_.value.code, out.out, out.err


@pytest.mark.parametrize("prog", COMMANDS)
def test_usage_names_the_command_as_it_is_typed(prog, capsys):
    code, out, _ = _exit(COMMANDS[prog], ["--help"], capsys)
    assert code == 0 and out.startswith(f"usage: {prog} "), out[:200]
    assert "__main__" not in out and ".py:" not in out


@pytest.mark.parametrize("prog, short, long", [
    ("python -m grader grade", "-o", "--out FILE"), ("python -m grader grade", "-p", "--problems"),
    ("python -m grader grade-all", "-j", "--jobs"), ("python -m grader grade-all", "-p", "--problems"),
    ("python -m grader grade-all", None, "--out-dir DIR"), ("python -m grader make-starter", None, "--out-dir DIR"),
    ("python -m grader make-autograder", "-o", "--out FILE"), ("python dev/gate.py", "-o", "--out FILE"),
    ("python dev/gate.py", "-p", "--problems"), ("python dev/gate.py", None, "--keep-dir DIR"),
    ("python dev/hostile.py", "-o", "--out FILE"), ("python dev/hostile.py", None, "--keep"),
])
def test_one_meaning_per_option(prog, short, long, capsys):
    _, out, _ = _exit(COMMANDS[prog], ["--help"], capsys)
    flag, _, metavar = long.partition(" ")
    assert f"{flag} {metavar}".strip() in out or (not metavar and flag in out), (prog, long, out)
    if short:
        assert f"{short} " in out, (prog, short)


@pytest.mark.parametrize("prog, argv, says", [
    ("python -m grader grade-all", ["class", "--out", "d"], "grader grade-all: grade-all writes a folder: use --out-dir DIR"),
    ("python -m grader make-starter", ["--out", "d"],
     "grader make-starter: make-starter writes a folder: use --out-dir DIR (and --zip FILE for the zip)"),
    ("python dev/gate.py", ["--json", "t.json"], "gate: --json FILE is now -o/--out FILE"),
    ("python dev/gate.py", ["--keep", "d"], "gate: --keep DIR is now --keep-dir DIR"),
    ("python dev/hostile.py", ["--json", "t.json"], "hostile: --json FILE is now -o/--out FILE"),
])
def test_an_old_spelling_stops_with_one_line(prog, argv, says, capsys):
    code, _, err = _exit(COMMANDS[prog], argv, capsys)
    assert code == 2 and err.strip() == says


def test_the_gate_takes_problems_as_a_list_and_its_old_repeated_option():
    assert gate.parse_args(["-p", "3,1"]).problems == [1, 3]
    assert gate.parse_args(["--problem", "2", "--problem", "1"]).problems == [1, 2]
    assert gate.parse_args([]).problems == [1, 2, 3]
    args = gate.parse_args(["-o", "g.json", "--keep-dir", "k"])
    assert (args.out, args.keep_dir) == ("g.json", "k")


def test_dead_options_are_gone(capsys):
    code, _, err = _exit(gate.main, ["--all"], capsys)
    assert code == 2 and "unrecognized arguments: --all" in err
    for main in (grade.parse_args, grade_all.main):
        code, _, err = _exit(main, ["x", "--out-dir", "d", "--shared-user"], capsys)
        assert code == 2 and "unrecognized arguments" in err


@pytest.mark.parametrize("command", [
    ["-m", "grader", "make-starter", "--help"],
    ["tools/make_submission.py", "--help"],
    ["tools/make_writeup.py", "--help"],
])
def test_help_names_no_path_of_this_machine(command):
    """A default shown in --help is said in words: the repository's path is this machine's."""
    import subprocess
    import sys
    from grader.layout import REPO_ROOT
    proc = subprocess.run([sys.executable, *command], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert str(REPO_ROOT) not in proc.stdout, proc.stdout
