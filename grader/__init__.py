"""The CS237B HW1 grading engine.

Modules, by job:

    layout      graded and given files, handout parts and their order, where the data sets are
    points      tests/points.toml: points per part, end-to-end points, time limits
    source      read a submission's file as Python reads it (BOM, encoding cookie, CRLF)
    regions     the graded regions: find them (by position against the reference), strip
                them for the starter kit, splice a submission's part into the reference
    run         what one grading run holds: the kit root under test, notes, the access log
    loading     import a problem's modules from the kit root (in the trusted process)
    feedback    kit.explain and the short, student-safe failure messages
    kit         what tests import: load, load_part, worker, explain, shared_dataset, ...
    plugin      the pytest plugin: --kit-root, markers, the score table, the results files
    results     the results document of a grading and its Gradescope writer
    events      a tiny pytest plugin that streams test events to `grader grade`
    pipes       reading a child's output with a cap
    intake      a submission as handed in, laid out as a kit root of its graded files
    setup_checks  can this machine grade: data sets, tests, the student user
    testlist    the graded tests, collected once and cached
    runner      one problem's tests in a child pytest process, with the watchdog
    grading     one submission's grading (Options: its limits) and its score table
    class_report  a class's grades.csv, scores.png and report.md; its shards and their merge
    cli         what the command lines share (option names, old spellings that stop)
    sandbox/    where the submission's code runs, trusted side: accounts (the student user),
                shield (the reference out of its reach), limits, userfiles, processes (the
                zygote, worker processes), answers, client (kit.worker), scripts;
                sandbox/worker/: what is copied into each worker (runtime, entry, codec,
                guard, walls, messages)
    commands/   grade, grade_all, make_starter, make_autograder (python -m grader ...)

Nothing here imports TensorFlow at module level: a worker imports it, the tests do. What the
student's self-check shares with the grader (file tables, part labels, hints) is tests/kitcore.py,
shipped with the starter kit and imported here like any module.
"""
import sys as _sys
from pathlib import Path as _Path

_TESTS = str(_Path(__file__).resolve().parents[1] / "tests")
if _TESTS not in _sys.path:
    _sys.path.append(_TESTS)
