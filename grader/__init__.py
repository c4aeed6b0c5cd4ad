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
    sandbox/    where the submission's code runs: policy (user, limits, kill), client (starts
                workers), runtime (inside a worker), codec, guard, messages, scripts
    commands/   grade, grade_all, make_starter, make_autograder (python -m grader ...)

Nothing here imports TensorFlow at module level: a worker imports it, the tests do.
"""
