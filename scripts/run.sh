#!/usr/bin/env bash
# Placeholder until the distributed stack lands (issue 4): says so and exits non-zero.
echo 'run.sh: the distributed stack is not built yet' >&2
exit 1
