# Sourced by the scripts that start DDS processes (deploy/demo.sh, server/bench/*.sh): take_dds_domain
# sets `domain` to the first DDS domain of 20..209 that no other run or test holds, starting from a place
# derived from the shell's pid. It holds an flock on /tmp/dnmap-dds-domains/<domain>.lock, as the tests
# take theirs (tests/test_domain.hpp), on a descriptor that the processes the script starts inherit, so
# the domain stays taken until the script and all of them have ended.
take_dds_domain() {
  local d i fd
  mkdir -p /tmp/dnmap-dds-domains
  for ((i = 0; i < 190; ++i)); do
    d=$((20 + ($$ + i) % 190))
    exec {fd}>>"/tmp/dnmap-dds-domains/$d.lock"
    if flock -n "$fd"; then
      domain=$d
      return 0
    fi
    exec {fd}>&-
  done
  echo "$0: no free DDS domain in 20..209 (/tmp/dnmap-dds-domains)" >&2
  return 1
}
