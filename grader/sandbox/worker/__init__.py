"""What runs inside a worker process, copied into each sandbox as this folder: the runtime that
calls the submission's code (runtime), the frames it speaks in (codec), the audit-hook guard
(guard), the walls it puts up (walls), how errors read (messages) and how the submission's
modules are loaded (modules). The standard library and numpy only: nothing here may import the
rest of grader/, the tests or TensorFlow at import time."""
