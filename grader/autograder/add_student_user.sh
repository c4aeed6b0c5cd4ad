#!/usr/bin/env bash
# Create the unprivileged user the student's code runs as (root only):
#   add_student_user.sh NAME [FOLDER ...]
# It gets a uid and a group of its own, from 60100 up, that own nothing in the FOLDERs (the kit,
# its Python, the data): plain `useradd --system` may hand out a uid that files there already
# carry (a checkout made by a host account), and a student user that owns the kit could rewrite
# it (the grader refuses such a user). Nothing happens when NAME exists.
set -euo pipefail
name=$1
shift
id -u "$name" >/dev/null 2>&1 && exit 0
n=60100
owned() { [ $# -gt 0 ] && [ -n "$(find "$@" -xdev \( -uid "$n" -o -gid "$n" \) -print -quit 2>/dev/null)" ]; }
while getent passwd "$n" >/dev/null || getent group "$n" >/dev/null || owned "$@"; do
    n=$((n + 1))
done
groupadd --system --gid "$n" "$name"
useradd --system --no-create-home --shell /usr/sbin/nologin --uid "$n" --gid "$n" "$name"
