"""Where a submission's code runs: worker processes behind a user switch, limits and a guard.

The trusted side:
    accounts   the student user, one grading per user at a time, ending its processes
    shield     the reference out of its reach: the repository hardened, what a worker may read
    limits     resource limits, the small environment, the one clock rule, how a crash reads
    userfiles  lending folders and taking them back, removing what the user left
    processes  the sandbox root, the zygote, one worker process and its pipes
    answers    what a worker sends back, read under the trusted side's own caps
    client     kit.worker: one worker per handout part, probe calls into it
    scripts    a student's whole script in the same sandbox (end-to-end checks)

worker/ is copied into each sandbox as a folder (with tests/kitcore.py) and imported there without
the rest of the package: runtime, entry, codec, guard, walls, messages (see its __init__).
"""
