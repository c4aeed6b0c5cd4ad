"""The student README's set-up blocks, one per platform, work as written (instructor test).

The blocks live in grader/starter_README.md, each fenced code block after a label comment
`<!-- setup:NAME -->` (macos, windows-powershell, windows-cmd, linux, conda). The starter is
cut with make_starter.write_starter, and its README.md (the generated one) is what is read.

- The Linux block runs, line for line, in bash, in a copy of the starter: it makes a fresh
  venv there, activates it and runs `python -m pip install -r requirements.txt`, then
  `python check.py --help` runs in that venv. The macOS block runs the same way in zsh where
  zsh is installed (skipped, saying so, elsewhere): on Linux its venv has the same layout.
  To stay fast and offline, pip may not use an index (PIP_NO_INDEX) and finds the packages
  already installed in the environment running this test: once the new venv has its own pip
  (ensurepip, as usual), a sitecustomize.py on PYTHONPATH appends this environment's
  site-packages to the new venv's sys.path, so pip reports each requirement as already
  satisfied, or fails naming the one it cannot find. KIT_SETUP_ONLINE=1 runs the blocks as
  a student would, downloading everything (minutes).
- The Windows and conda blocks cannot run here: their commands, and the macOS block's, are
  checked (interpreters and versions allowed by requires-python, the venv's activation
  paths, the files they name present in the starter, no `&&` or `source` where the shell
  lacks them).
"""
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import time
import venv
from pathlib import Path

import pytest
from packaging.specifiers import SpecifierSet
from packaging.version import Version

from grader.commands import make_starter

BLOCK_RE = re.compile(r"<!-- setup:([\w-]+) -->\n```(\w+)\n(.*?)\n```", re.S)
FENCES = {"macos": "zsh", "windows-powershell": "powershell", "windows-cmd": "bat",
          "linux": "bash", "conda": "bash"}
WINDOWS = ("windows-powershell", "windows-cmd")
# How each block's shell activates the venv `.venv` (CPython's venv layout on each OS).
ACTIVATE = {"macos": "source .venv/bin/activate", "linux": ". .venv/bin/activate",
            "windows-powershell": r".venv\Scripts\Activate.ps1",
            "windows-cmd": r".venv\Scripts\activate.bat"}
INSTALL = "-m pip install -r requirements.txt"


@pytest.fixture(scope="module")
def blocks(starter):
    """{name: (fence language, [command lines])} of the starter README's set-up blocks."""
    text = (starter / "README.md").read_text(encoding="utf-8")
    found = {}
    for name, lang, body in BLOCK_RE.findall(text):
        assert name not in found, f"two set-up blocks labelled {name!r}"
        found[name] = (lang, [line.strip() for line in body.splitlines() if line.strip()])
    return found


def requires_python(starter) -> SpecifierSet:
    # (read with a pattern, not tomllib: Python 3.10 has none)
    for pyproject in (starter / "pyproject.toml", make_starter.REPO_ROOT / "pyproject.toml"):
        if pyproject.is_file():
            spec = re.search(r'^requires-python\s*=\s*"([^"]+)"', pyproject.read_text(encoding="utf-8"), re.M)
            if spec:
                return SpecifierSet(spec.group(1))
    pytest.fail("no requires-python in the starter's or the repository's pyproject.toml")


def interpreter_versions(name, line):
    """The Python versions a command line names: py -3.12, python3.12, python=3.12."""
    pattern = {"conda": r"\bpython=(\d+\.\d+)"}.get(name, r"(?:\bpy -|\bpython)(\d+\.\d+)\b")
    return re.findall(pattern, line)


def test_every_platform_has_its_block(blocks):
    assert set(blocks) == set(FENCES), f"set-up blocks found: {sorted(blocks)}"
    for name, (lang, lines) in blocks.items():
        assert lang == FENCES[name], f"the {name} block is fenced as {lang!r}, not {FENCES[name]!r}"
        assert 3 <= len(lines) <= 8, f"the {name} block has {len(lines)} lines"


def test_the_starter_ships_what_the_blocks_name(starter, blocks):
    for name, (_, lines) in blocks.items():
        for line in lines:
            for file in re.findall(r"[\w.-]+\.(?:txt|py)\b", line):
                assert (starter / file).is_file(), f"the {name} block names {file}, which the starter lacks"
    for file in ("requirements.txt", "check.py", "pyproject.toml"):
        assert (starter / file).is_file(), f"the starter lacks {file}"
    # Students install requirements.txt alone: the development file stays behind.
    assert not (starter / "requirements-dev.txt").exists(), "the starter ships requirements-dev.txt"
    assert "requirements-dev" not in (starter / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("name", sorted(FENCES))
def test_block_commands(starter, blocks, name):
    lang, lines = blocks[name]
    allowed = requires_python(starter)
    text = "\n".join(lines)
    versions = [v for line in lines for v in interpreter_versions(name, line)]
    if name in WINDOWS:
        assert versions, f"the {name} block names no Python version (py -3.X)"
    for v in versions:
        assert Version(v) in allowed, f"the {name} block uses Python {v}, outside requires-python {allowed}"
    install = [line for line in lines if line.endswith(INSTALL) or line == "pip install -r requirements.txt"]
    assert len(install) == 1, f"the {name} block does not install requirements.txt once: {lines}"
    tf_check = [line for line in lines if " -c " in line]
    assert len(tf_check) == 1 and lines.index(tf_check[0]) > lines.index(install[0]), \
        f"the {name} block does not end with a check that TensorFlow imports"
    code = tf_check[0].split(" -c ", 1)[1]
    assert code.startswith('"') and code.endswith('"') and '"' not in code[1:-1], \
        f"{name}: the -c code must be one double-quoted word in every shell: {code}"
    compile(code[1:-1], f"<{name} block>", "exec")

    if name == "conda":
        assert lines[0].startswith("conda create -n cs237b python=") and lines[1] == "conda activate cs237b"
        return
    # A venv in .venv made by an allowed interpreter, then activated with this shell's script.
    create = [line for line in lines if line.endswith("-m venv .venv")]
    assert len(create) == 1, f"the {name} block does not make one venv in .venv: {lines}"
    assert ACTIVATE[name] in lines, f"the {name} block does not activate .venv with {ACTIVATE[name]!r}"
    assert lines.index(create[0]) < lines.index(ACTIVATE[name]) < lines.index(install[0])
    if name in WINDOWS:
        assert "&&" not in text, f"{name}: Windows PowerShell 5.1 has no &&"
        assert not re.search(r"\bsource\b", text), f"{name}: no `source` command in {name}"
        assert "/" not in text.replace(code, ""), f"{name}: Windows paths use backslashes"
        assert "bin" not in re.split(r"[\\ ]", text), f"{name}: a Windows venv has Scripts, not bin"
        assert create[0].startswith("py -3."), f"{name}: make the venv with the py launcher"
        if name == "windows-cmd":
            assert "#" not in text and "$" not in text, "cmd has no # comments and no $ variables"
        else:  # the execution-policy way out is in the README's text
            readme = (starter / "README.md").read_text(encoding="utf-8")
            assert "Set-ExecutionPolicy -Scope CurrentUser RemoteSigned" in readme
        # venv writes Activate.ps1 on every OS (its "common" scripts); activate.bat on Windows.
        assert (Path(venv.__file__).parent / "scripts" / "common" / "Activate.ps1").is_file()
    else:
        assert "\\" not in text, f"{name}: POSIX paths use slashes"
        for line in lines:
            shlex.split(line)  # valid shell quoting
    if name == "macos":  # a fresh Mac has python3, not python; zsh
        assert all(line.split()[0] in ("python3", "source") for line in lines), lines


def _overlay(tmp: Path) -> Path:
    """A folder for PYTHONPATH whose sitecustomize.py appends this environment's site-packages
    to any other venv's sys.path once that venv has a pip of its own (after ensurepip)."""
    here = sysconfig.get_paths()["purelib"]
    folder = tmp / "overlay"
    folder.mkdir()
    (folder / "sitecustomize.py").write_text(
        "import glob, os, site, sys\n"
        f"HERE = {here!r}\n"
        "mine = glob.glob(os.path.join(sys.prefix, 'lib', 'python*', 'site-packages', 'pip-*.dist-info'))\n"
        "if os.path.realpath(sys.prefix) != os.path.realpath(sys.base_prefix) and mine \\\n"
        "        and HERE not in sys.path:\n"
        "    site.addsitedir(HERE)\n", encoding="utf-8")
    return folder


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("name, shell", [("linux", "bash"), ("macos", "zsh")])
def test_block_runs_in_a_fresh_venv(starter, blocks, tmp_path, name, shell):
    if sys.platform == "win32" or not shutil.which(shell):
        pytest.skip(f"the {name} block runs in {shell}, which this machine lacks")
    kit = tmp_path / "student"
    shutil.copytree(starter, kit)
    _, lines = blocks[name]
    script = "set -e\n" + "\n".join(lines) + (
        "\npython check.py --help\n"
        "python -c \"import sys; print('PREFIX=' + sys.prefix)\"\n")
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONHOME", "PYTHONPATH")}
    # python3 is this test's interpreter (a venv's python3 makes venvs from its base Python).
    env["PATH"] = os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", "")
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    online = os.environ.get("KIT_SETUP_ONLINE") == "1"
    if not online:
        env.update(PIP_NO_INDEX="1", PYTHONPATH=str(_overlay(tmp_path)))
    start = time.monotonic()
    proc = subprocess.run([shell, "-c", script], cwd=kit, env=env, capture_output=True, text=True,
                          timeout=1800 if online else 840)
    took = time.monotonic() - start
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"the {name} block failed (exit {proc.returncode}, {took:.0f} s):\n{out[-4000:]}"
    assert (kit / ".venv" / "pyvenv.cfg").is_file(), "the block made no venv in .venv"
    prefix = re.search(r"^PREFIX=(.*)$", proc.stdout, re.M)
    assert prefix and Path(prefix.group(1)).resolve() == (kit / ".venv").resolve(), \
        f"python after activation is not the new venv's: {prefix and prefix.group(1)}"
    tf_version = re.search(r"^(\d+)\.(\d+)\.\d+\S*$", proc.stdout, re.M)
    assert tf_version and (int(tf_version.group(1)), int(tf_version.group(2))) >= (2, 18), \
        f"the block's TensorFlow check printed no version 2.18+:\n{proc.stdout[-2000:]}"
    assert "python check.py 1.ii" in proc.stdout, f"check.py --help in the new venv:\n{out[-2000:]}"
    version = re.search(r"^Python (\d+\.\d+)", proc.stdout, re.M)
    assert version and Version(version.group(1)) in requires_python(starter), proc.stdout[:200]
