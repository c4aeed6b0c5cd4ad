"""Where a submission's code runs: worker processes behind a user switch, limits and a guard.

    policy    the student user, resource limits, environment, killing what a worker left
    client    the trusted side: starts one worker per handout part and calls probes in it
    runtime   inside a worker: imports the submission, runs probe calls, answers with values
    codec     the wire format (JSON and .npy blobs, never pickle on the way back)
    guard     the audit hook that narrows what code in a worker may do
    messages  how an error reads to a student (both sides of the wall)
    modules   run a problem's file as a module with its sibling imports (both sides)
    scripts   run a student's whole script in the same sandbox (end-to-end checks)

runtime, codec, guard, messages and modules are copied into the sandbox and imported there without the
rest of the package: they import only the standard library, numpy, and each other.
"""
