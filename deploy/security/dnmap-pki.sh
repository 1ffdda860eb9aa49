#!/usr/bin/env bash
# The DDS-Security PKI of a DNMap fleet, with openssl only (docs/security.md):
#   dnmap-pki.sh init DIR [--robots N] [--clients M] [--server NAME] [--days D]
#       a new identity CA and permissions CA, the signed governance document, an empty CRL, and the
#       identity certificate, key and signed permissions of the server, robot_0..robot_{N-1} and
#       client_0..client_{M-1} (defaults: 3 robots, 1 client, server "server", 3650 days)
#   dnmap-pki.sh enrol DIR robot|client|server NAME   one more identity (a new robot: `enrol DIR robot robot_7`)
#   dnmap-pki.sh revoke DIR NAME                      revokes NAME's certificate and rewrites DIR/crl.pem
#   dnmap-pki.sh show DIR                             every identity, whether it is revoked, and its handshake
#                                                     order key (of a secured Fast DDS / Cyclone DDS pair, the
#                                                     one with the lower key must run Cyclone: docs/security.md)
# Layout of DIR (what dnmap-server's security.dir and the clients' --security take):
#   identity_ca.pem permissions_ca.pem governance.p7s crl.pem    shared by every participant
#   NAME/cert.pem NAME/key.pem NAME/permissions.p7s             one folder per identity (key: that host only)
#   ca/                                                         CA keys and databases: keep them off the fleet
# Permissions bind identity to data: robot NAME may publish submaps only in partition robot/NAME (the server
# takes the robot id from it), only the server may publish tiles, deltas, the model, acks and the status,
# and clients may only read.
set -euo pipefail

die() { echo "dnmap-pki: $*" >&2; exit 2; }
command -v openssl >/dev/null || die "openssl is not installed (deploy/install-deps.sh installs it)"

usage() { awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "${BASH_SOURCE[0]}"; }

# Names end up in certificate subjects, permission grants and DDS partitions: no wildcard, slash or comma.
check_name() {
  [[ $1 =~ ^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$ ]] ||
    die "identity name '$1' must be 1-64 characters of A-Z a-z 0-9 _ . - (starting with a letter or digit)"
}

domain_max=230   # Cyclone DDS parses domain ids 0..230 only (Fast DDS: 0..232)
topics_map='<topic>dnmap/tiles</topic><topic>dnmap/tile_deltas</topic><topic>dnmap/model</topic><topic>dnmap/status</topic>'

openssl_conf() {  # $1: CA folder
  cat > "$1/openssl.cnf" <<EOF
[ ca ]
default_ca = dnmap_ca
[ dnmap_ca ]
dir = $1
database = \$dir/index.txt
new_certs_dir = \$dir/issued
serial = \$dir/serial
crlnumber = \$dir/crlnumber
default_md = sha256
default_crl_days = $2
policy = any
unique_subject = no
copy_extensions = none
[ any ]
organizationName = supplied
organizationalUnitName = optional
commonName = supplied
[ req ]
distinguished_name = dn
[ dn ]
[ v3_ca ]
basicConstraints = critical, CA:true
keyUsage = critical, keyCertSign, cRLSign, digitalSignature
subjectKeyIdentifier = hash
[ v3_identity ]
basicConstraints = critical, CA:false
keyUsage = critical, digitalSignature, keyAgreement
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
EOF
}

make_ca() {  # $1: folder, $2: common name, $3: days
  mkdir -p "$1/issued"
  : > "$1/index.txt"
  echo 01 > "$1/serial"
  echo 01 > "$1/crlnumber"
  openssl_conf "$1" "$3"
  openssl ecparam -name prime256v1 -genkey -noout -out "$1/ca.key" 2>/dev/null
  chmod 600 "$1/ca.key"
  openssl req -new -x509 -config "$1/openssl.cnf" -extensions v3_ca -key "$1/ca.key" -sha256 -days "$3" \
    -subj "/O=DNMap/CN=$2" -out "$1/ca.pem"
}

sign_document() {  # $1: xml in, $2: p7s out; signed by the permissions CA (S/MIME, clear text)
  openssl smime -sign -in "$1" -text -out "$2" -signer "$dir/ca/permissions/ca.pem" \
    -inkey "$dir/ca/permissions/ca.key"
}

iso() { date -u -d "$1" +%Y-%m-%dT%H:%M:%S; }

governance() {
  cat > "$dir/governance.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>$domain_max</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>false</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
  sign_document "$dir/governance.xml" "$dir/governance.p7s"
}

# The allow rule of each role (topics and partitions; everything else is denied).
rules() {  # $1: role, $2: name
  case $1 in
    server)
      echo "<publish><topics>$topics_map<topic>dnmap/submap_acks</topic></topics></publish>"
      echo "<subscribe><topics><topic>dnmap/submaps</topic></topics><partitions><partition>robot/*</partition></partitions></subscribe>"
      # The server's tile watch reads its own tile topics (a tile it did not write is answered).
      echo "<subscribe><topics><topic>dnmap/tiles</topic><topic>dnmap/tile_deltas</topic></topics></subscribe>"
      ;;
    robot)
      echo "<publish><topics><topic>dnmap/submaps</topic></topics><partitions><partition>robot/$2</partition></partitions></publish>"
      echo "<subscribe><topics><topic>dnmap/submap_acks</topic>$topics_map</topics></subscribe>"
      ;;
    client)
      echo "<subscribe><topics>$topics_map</topics></subscribe>"
      ;;
  esac
}

enrol() {  # $1: role, $2: name
  local role=$1 name=$2
  check_name "$name"
  [[ $role == server || $role == robot || $role == client ]] || die "role '$role' is not robot, client or server"
  [[ -e $dir/$name ]] && die "identity $name already exists in $dir (revoke it and pick another name)"
  mkdir -p "$dir/$name"
  local days
  days=$(cat "$dir/ca/days")
  openssl ecparam -name prime256v1 -genkey -noout -out "$dir/$name/key.pem" 2>/dev/null
  chmod 600 "$dir/$name/key.pem"
  openssl req -new -config "$dir/ca/identity/openssl.cnf" -key "$dir/$name/key.pem" \
    -subj "/O=DNMap/OU=$role/CN=$name" -out "$dir/$name/cert.csr"
  openssl ca -batch -notext -config "$dir/ca/identity/openssl.cnf" -extensions v3_identity -days "$days" \
    -cert "$dir/ca/identity/ca.pem" -keyfile "$dir/ca/identity/ca.key" -in "$dir/$name/cert.csr" \
    -out "$dir/$name/cert.pem" 2>/dev/null || die "openssl ca could not issue the certificate of $name"
  rm -f "$dir/$name/cert.csr"
  local subject
  subject=$(openssl x509 -in "$dir/$name/cert.pem" -noout -subject -nameopt RFC2253 | sed 's/^subject=//')
  cat > "$dir/$name/permissions.xml" <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$role $name">
      <subject_name>$subject</subject_name>
      <validity>
        <not_before>$(iso "yesterday")</not_before>
        <not_after>$(iso "$days days")</not_after>
      </validity>
      <allow_rule>
        <domains><id_range><min>0</min><max>$domain_max</max></id_range></domains>
        $(rules "$role" "$name")
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
  sign_document "$dir/$name/permissions.xml" "$dir/$name/permissions.p7s"
  echo "$role" > "$dir/$name/role"
  echo "dnmap-pki: enrolled $role $name ($subject)"
}

write_crl() {
  openssl ca -gencrl -config "$dir/ca/identity/openssl.cnf" -cert "$dir/ca/identity/ca.pem" \
    -keyfile "$dir/ca/identity/ca.key" -out "$dir/crl.pem" 2>/dev/null || die "openssl ca could not write the CRL"
}

cmd=${1:-}
[[ $cmd == -h || $cmd == --help || -z $cmd ]] && { usage; [[ -n $cmd ]]; exit $?; }
shift
[[ $# -ge 1 ]] || die "$cmd needs the PKI folder (see --help)"
dir=$1
shift
case $cmd in
  init)
    robots=3 clients=1 server=server days=3650
    while [[ $# -gt 0 ]]; do
      case $1 in
        --robots) robots=${2:?--robots needs a number}; shift 2 ;;
        --clients) clients=${2:?--clients needs a number}; shift 2 ;;
        --server) server=${2:?--server needs a name}; shift 2 ;;
        --days) days=${2:?--days needs a number}; shift 2 ;;
        *) die "init: unknown option '$1'" ;;
      esac
    done
    [[ $robots =~ ^[0-9]+$ && $clients =~ ^[0-9]+$ && $days =~ ^[1-9][0-9]*$ ]] ||
      die "init: --robots and --clients take a count, --days a positive number"
    [[ -e $dir/ca ]] && die "$dir already holds a PKI (ca/): enrol or revoke there, or pick an empty folder"
    mkdir -p "$dir/ca"
    dir=$(cd "$dir" && pwd)
    echo "$days" > "$dir/ca/days"
    make_ca "$dir/ca/identity" "DNMap identity CA" "$days"
    make_ca "$dir/ca/permissions" "DNMap permissions CA" "$days"
    cp "$dir/ca/identity/ca.pem" "$dir/identity_ca.pem"
    cp "$dir/ca/permissions/ca.pem" "$dir/permissions_ca.pem"
    governance
    write_crl
    enrol server "$server"
    for ((i = 0; i < robots; ++i)); do enrol robot "robot_$i"; done
    for ((i = 0; i < clients; ++i)); do enrol client "client_$i"; done
    ;;
  enrol)
    [[ -f $dir/ca/identity/ca.key ]] || die "$dir holds no PKI (run init first)"
    dir=$(cd "$dir" && pwd)
    [[ $# -eq 2 ]] || die "enrol takes: DIR robot|client|server NAME"
    enrol "$1" "$2"
    ;;
  revoke)
    [[ -f $dir/ca/identity/ca.key ]] || die "$dir holds no PKI (run init first)"
    dir=$(cd "$dir" && pwd)
    [[ $# -eq 1 ]] || die "revoke takes: DIR NAME"
    check_name "$1"
    [[ -f $dir/$1/cert.pem ]] || die "no identity $1 in $dir"
    openssl ca -config "$dir/ca/identity/openssl.cnf" -cert "$dir/ca/identity/ca.pem" \
      -keyfile "$dir/ca/identity/ca.key" -revoke "$dir/$1/cert.pem" 2>/dev/null ||
      die "openssl ca could not revoke $1 (already revoked?)"
    write_crl
    echo "dnmap-pki: revoked $1; distribute $dir/crl.pem and restart the participants that should refuse it"
    ;;
  show)
    [[ -f $dir/identity_ca.pem ]] || die "$dir holds no PKI"
    for cert in "$dir"/*/cert.pem; do
      name=$(basename "$(dirname "$cert")")
      state=valid
      openssl verify -crl_check -CAfile "$dir/identity_ca.pem" -CRLfile "$dir/crl.pem" "$cert" >/dev/null 2>&1 ||
        state=revoked
      # PKI-DH derives a participant's GUID from the SHA-256 of its certificate's subject (DER); the lower
      # GUID leads the handshake. The subject is the sixth field of the TBSCertificate (after the version).
      off=$(openssl asn1parse -in "$cert" | awk -F: '/d=2 /{k++; if (k==6) {gsub(/ /,"",$1); print $1; exit}}')
      key=$(openssl asn1parse -in "$cert" -strparse "$off" -noout -out /dev/stdout | sha256sum | cut -c1-8)
      echo "$name $(cat "$dir/$name/role") $state $key"
    done
    ;;
  *) die "unknown command '$cmd' (init, enrol, revoke, show)" ;;
esac
