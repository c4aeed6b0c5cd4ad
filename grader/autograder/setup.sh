#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder image (Ubuntu base image).
# It installs Python 3.11 and the kit's requirements, creates the unprivileged user the
# student's code runs as, and checks that the kit can grade (data sets present, tests collect).
set -euo pipefail
SRC=/autograder/source
export DEBIAN_FRONTEND=noninteractive

apt-get update -y
if ! apt-get install -y --no-install-recommends python3.11 python3.11-venv; then
    # Ubuntu images without python3.11 in their archive (e.g. 24.04): the deadsnakes PPA has it.
    apt-get install -y --no-install-recommends software-properties-common gpg-agent
    add-apt-repository -y ppa:deadsnakes/ppa
    apt-get update -y
    apt-get install -y --no-install-recommends python3.11 python3.11-venv
fi

python3.11 -m venv /autograder/venv
/autograder/venv/bin/python -m pip install --quiet --upgrade pip
/autograder/venv/bin/python -m pip install --quiet -r "$SRC/kit/requirements.txt"

# The student's code runs as this user, in worker processes the tests start (grader/sandbox);
# the grading itself (tests, reference solution, results) runs as root.
# (A uid and group of its own, that own nothing of the kit, its Python or the data.)
bash "$SRC/kit/grader/autograder/add_student_user.sh" grader-student "$SRC" /autograder/venv
# What the user may read: the Python environment and the data sets. Nothing else of /autograder
# (the reference solution, the tests, the submission, the results) is readable by it; the folders
# above are passable only. The sandbox also re-checks the kit's folders when it starts.
chmod -R go-rwx "$SRC" /autograder/results 2>/dev/null || true
chmod 711 /autograder "$SRC"
chmod -R a+rX /autograder/venv
[ -d "$SRC/datasets" ] && chmod -R a+rX "$SRC/datasets"
chmod +x /autograder/run_autograder 2>/dev/null || true

# Fail the image build, not every submission, when the kit cannot grade.
(cd "$SRC/kit" && KIT_DATASETS="$SRC/datasets" /autograder/venv/bin/python -m grader grade --check-setup)
