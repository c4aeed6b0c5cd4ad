"""python -m grader COMMAND [options]

    grade SUBMISSION [-o results.json] [-p 1,2,3]                  grade one submission
    grade --check-setup                                            can this machine grade?
    grade-all SUBMISSIONS --out-dir DIR [-j 2] [--shard K/N]       grade a whole class (or a shard)
    grade-all --merge DIR1 DIR2 ... --out-dir DIR                  merge a class's shards
    make-starter [--out-dir build/starter] [--zip FILE]            cut the student starter kit
    make-autograder [-o build/autograder.zip] [--datasets DIR]     the Gradescope autograder

`python -m grader COMMAND --help` lists each command's options. Everywhere: -o/--out FILE is a
file the command writes, --out-dir DIR a folder, -p/--problems a comma list, -j/--jobs N.
"""
import sys

COMMANDS = {"grade": "grade", "grade-all": "grade_all", "make-starter": "make_starter",
            "make-autograder": "make_autograder"}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in COMMANDS:
        print(__doc__.strip(), file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    import importlib
    module = importlib.import_module(f"grader.commands.{COMMANDS[argv[0]]}")
    return module.main(argv[1:]) or 0


if __name__ == "__main__":
    sys.exit(main())
