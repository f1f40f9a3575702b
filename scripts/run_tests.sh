#!/usr/bin/env bash
# Run the whole test suite in an isolated DDS domain (sourced env: scripts/env.sh).
# A free ROS_DOMAIN_ID is claimed with a lock file for the run's duration, and discovery is
# kept to this host, so two runs on one machine never see each other.
set -uo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
source "$ROOT/scripts/domain.sh"
apds_claim_domain || exit 1
echo "[apds test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID, discovery localhost only"
cd "$ROOT"
python -m pytest -p no:cacheprovider "$@"
rc=$?
[ $rc -eq 5 ] && { echo "[apds test] no tests ran" >&2; exit 1; }
exit $rc
