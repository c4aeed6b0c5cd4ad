"""The command lines: python -m grader {grade,grade-all,make-starter,make-autograder}."""
