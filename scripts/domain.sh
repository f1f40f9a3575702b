# Source me: apds_claim_domain picks a ROS_DOMAIN_ID no other run on this machine holds.
# The claim is a lock on /tmp/apds-ros-domain-N.lock kept open by this shell's fd 9 until it
# exits. ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST keeps DDS discovery on this host.
# shellcheck shell=bash
apds_claim_domain() {
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  if [ -n "${APDS_DOMAIN_ID:-}" ]; then export ROS_DOMAIN_ID=$APDS_DOMAIN_ID; return 0; fi
  local start=$(( ($$ % 100) + 1 )) i d
  for i in $(seq 0 99); do
    d=$(( ((start + i - 1) % 100) + 1 ))
    exec 9>"/tmp/apds-ros-domain-$d.lock" || continue
    if flock -n 9; then export ROS_DOMAIN_ID=$d; return 0; fi
    exec 9>&-
  done
  echo "no free ROS_DOMAIN_ID in 1..100" >&2
  return 1
}
