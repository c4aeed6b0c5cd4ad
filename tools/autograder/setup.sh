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

# The student's code runs as this user (tools/grade.py switches to it when run as root).
id -u grader-student >/dev/null 2>&1 || \
    useradd --system --no-create-home --shell /usr/sbin/nologin grader-student
# It must read the kit (the current harness runs the student's code inside the test process,
# which needs the reference and the tests: see README, "what is not isolated yet"), and nothing
# of /autograder is writable by it.
chmod -R a+rX "$SRC" /autograder/venv
chmod +x /autograder/run_autograder 2>/dev/null || true

# Fail the image build, not every submission, when the kit cannot grade.
KIT_DATASETS="$SRC/datasets" /autograder/venv/bin/python "$SRC/kit/tools/grade.py" --check-setup
