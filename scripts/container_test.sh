#!/usr/bin/env bash
# shellcheck disable=SC2317  # cleanup and print_summary are run by traps
# Builds docker/Dockerfile for real and runs what it built, on a Debian 12 machine as root,
# without a container daemon and without `podman run` (which needs a runtime that can set
# rlimits; some hosts refuse that):
#
#   1. installs podman and debootstrap (and openssl) with apt when missing;
#   2. makes the debian:12 base with `debootstrap --variant=minbase bookworm` from the mirror of
#      /etc/apt/sources.list* and imports it as docker.io/library/debian:12;
#   3. checks the build context against .dockerignore: planted build trees, databases, fuzzing
#      output and editor files stay out, every file git tracks gets in;
#   4. builds the image (podman build --format docker --isolation chroot --network host);
#   5. exports the image's root filesystem and checks its contents: the five programs and the
#      health check, every shared library resolved, no compiler, test framework, nginx or Python;
#      runs hbrb_inspect, hbrb_convert and hbrb_train from it;
#   6. starts the image's entrypoint and default command (read from the image) in a chroot of
#      that filesystem as the image's user, on a free loopback port; runs the image's health
#      check, `hbrb_client health`, `info` and `transform` of real images; stops it with SIGTERM
#      and expects exit status 0;
#   7. does the same with the server on TLS (a self-signed certificate made here): the health
#      check with HBRB_TLS_CA / HBRB_TLS_SERVER_NAME passes, a plaintext one fails.
# Everything (podman's storage included) lives in one work directory, removed at the end,
# also on failure.
#
# Usage: scripts/container_test.sh [--work-dir DIR] [--keep] [--git-ref REF] [--jobs N] [--no-build]
#   --work-dir DIR  where the podman storage, the base and the exported filesystem go
#                   (default: a new directory under /var/tmp); a kept one is reused: its base
#                   image and build layers make a rerun faster
#   --keep          leave the work directory (and the images in it) in place
#   --git-ref REF   build from `git archive REF` instead of the working tree
#   --jobs N        compile jobs in the build stage (default: every core)
#   --no-build      test the image a kept --work-dir already holds (after changes to this script)
# Environment: HBRB_CONTAINER_MIN_FREE_GB (default 16) free space the work directory needs.
set -euo pipefail
# The whole script is one block, read before it runs: editing the file meanwhile is harmless.
{

repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work_dir=""
keep=0
git_ref=""
jobs=""
no_build=0
min_free_gb="${HBRB_CONTAINER_MIN_FREE_GB:-16}"

usage() {
  sed -n '/^# Usage:/,/^# Environment:/p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2
  exit 2
}
while [ $# -gt 0 ]; do
  case "$1" in
    --work-dir) [ $# -ge 2 ] || usage; work_dir="$2"; shift 2 ;;
    --keep) keep=1; shift ;;
    --git-ref) [ $# -ge 2 ] || usage; git_ref="$2"; shift 2 ;;
    --jobs)
      [ $# -ge 2 ] || usage
      [[ "$2" =~ ^[1-9][0-9]{0,3}$ ]] || { echo "container_test: --jobs wants 1..9999, not '$2'" >&2; exit 2; }
      jobs="$2"; shift 2 ;;
    --no-build) no_build=1; shift ;;
    -h | --help) usage ;;
    *) echo "container_test: unknown argument '$1'" >&2; usage ;;
  esac
done

image_tag="localhost/hbrb:container-test"
base_tag="docker.io/library/debian:12"
container_name="hbrb-container-test-$$"

# ---------------------------------------------------------------------------------------------
# Steps, timings and failure.

script_start=$(date +%s)
step_names=()
step_seconds=()
current_step=""
current_start=0

now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

step() {
  finish_step
  current_step="$1"
  current_start=$(now)
  echo
  echo "==> [$(date -u +%H:%M:%S)] ${current_step}"
}

finish_step() {
  if [ -n "${current_step}" ]; then
    local seconds
    seconds=$(elapsed "${current_start}" "$(now)")
    step_names+=("${current_step}")
    step_seconds+=("${seconds}")
    echo "    ${current_step}: ${seconds} s"
    current_step=""
  fi
}

fail() {
  echo "container_test: FAILED in step '${current_step:-setup}': $*" >&2
  exit 1
}

note() { echo "    $*"; }

print_summary() {
  local total
  total=$(elapsed "${script_start}" "$(now)")
  echo
  echo "==> step times"
  local i
  for i in "${!step_names[@]}"; do
    printf '    %7s s  %s\n' "${step_seconds[$i]}" "${step_names[$i]}"
  done
  printf '    %7s s  total\n' "${total}"
}

# ---------------------------------------------------------------------------------------------
# Clean-up, also after a failure or an interrupt.

server_pid=""
mounted=()
created_work_dir=0

cleanup() {
  local status=$?
  set +e
  trap - EXIT INT TERM
  finish_step > /dev/null 2>&1
  current_step="clean-up"
  current_start=$(now)
  if [ -n "${server_pid}" ] && kill -0 "${server_pid}" 2>/dev/null; then
    echo "container_test: stopping the server (pid ${server_pid})" >&2
    kill -KILL "${server_pid}" 2>/dev/null
    wait "${server_pid}" 2>/dev/null
  fi
  local i
  for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do
    umount "${mounted[$i]}" 2>/dev/null || umount -l "${mounted[$i]}" 2>/dev/null ||
      echo "container_test: could not unmount ${mounted[$i]}" >&2
  done
  if [ -n "${work_dir}" ] && [ -d "${work_dir}/storage" ]; then
    pod rm -f "${container_name}" > /dev/null 2>&1
  fi
  if [ "${keep}" = 1 ]; then
    [ -n "${work_dir}" ] && echo "container_test: kept ${work_dir} (--keep)"
  elif [ -n "${work_dir}" ] && [ -d "${work_dir}" ]; then
    # Nothing may still be mounted inside before removing it.
    if grep -q " ${work_dir}/" /proc/self/mounts; then
      echo "container_test: mounts remain under ${work_dir}; left in place" >&2
    elif [ "${created_work_dir}" = 1 ]; then
      rm -rf --one-file-system "${work_dir}"
    else
      # A directory given with --work-dir: only what this script made in it goes.
      (cd "${work_dir}" && rm -rf --one-file-system storage tmp rootfs source base-root planted \
        context.* ./*.list ./*.expected ./*.diff ./*.log plain.out)
      rmdir "${work_dir}" 2>/dev/null
    fi
  fi
  [ "${status}" -ne 0 ] && echo "container_test: exit status ${status}" >&2
  finish_step
  print_summary
  exit "${status}"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# ---------------------------------------------------------------------------------------------
# Preconditions and tools.

step "preconditions and tools"
[ "$(id -u)" -eq 0 ] || fail "run as root (debootstrap, chroot and mounts need it)"
if ! grep -q '^VERSION_ID="12"' /etc/os-release 2>/dev/null; then
  note "warning: not Debian 12 ($(. /etc/os-release 2>/dev/null; echo "${PRETTY_NAME:-unknown}")); continuing"
fi
missing=()
command -v podman > /dev/null || missing+=(podman)
command -v debootstrap > /dev/null || missing+=(debootstrap)
command -v openssl > /dev/null || missing+=(openssl)
if [ ${#missing[@]} -gt 0 ]; then
  note "installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
note "$(podman --version), debootstrap $(dpkg-query -W -f='${Version}' debootstrap)"

if [ -z "${work_dir}" ]; then
  mkdir -p /var/tmp
  work_dir="$(mktemp -d /var/tmp/hbrb-container-test.XXXXXX)"
  created_work_dir=1
else
  mkdir -p "${work_dir}"
  work_dir="$(cd "${work_dir}" && pwd)"
fi
[ "${work_dir}" != "/" ] || fail "--work-dir / is not a work directory"
note "work directory ${work_dir}"
free_kb=$(df -Pk "${work_dir}" | awk 'NR == 2 { print $4 }')
note "free space there: $((free_kb / 1024 / 1024)) GiB (needed: ${min_free_gb} GiB)"
[ "${free_kb}" -ge $((min_free_gb * 1024 * 1024)) ] ||
  fail "${work_dir} has $((free_kb / 1024 / 1024)) GiB free; podman's vfs storage needs about" \
       "${min_free_gb} GiB (HBRB_CONTAINER_MIN_FREE_GB overrides)"
mkdir -p "${work_dir}/tmp" "${work_dir}/storage/root" "${work_dir}/storage/run"
export TMPDIR="${work_dir}/tmp"

# podman on a storage of its own: nothing of the machine's other images is touched.
pod() {
  podman --root "${work_dir}/storage/root" --runroot "${work_dir}/storage/run" \
    --storage-driver vfs --cgroup-manager cgroupfs --events-backend file "$@"
}

# ---------------------------------------------------------------------------------------------
# The debian:12 base.

# The Debian mirror (and the security mirror) apt uses here, from one-line and deb822 sources.
apt_mirror() {
  local suite="$1" fallback="$2" uri
  uri=$(
    {
      cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null |
        awk -v s="${suite}" '$1 == "deb" { i = 2; if ($2 ~ /^\[/) { while ($i !~ /\]$/) i++; i++ }
                                           if ($(i + 1) == s) { print $i; exit } }'
      for f in /etc/apt/sources.list.d/*.sources; do
        [ -f "$f" ] || continue
        awk -v s="${suite}" 'BEGIN { RS = ""; FS = "\n" }
          { uris = ""; suites = ""; deb = 0
            for (i = 1; i <= NF; i++) {
              if ($i ~ /^URIs:/) { uris = $i; sub(/^URIs:[ \t]*/, "", uris) }
              if ($i ~ /^Suites:/) { suites = " " $i " "; sub(/^ Suites:/, " ", suites) }
              if ($i ~ /^Types:.*(^|[ \t])deb([ \t]|$)/) deb = 1
            }
            if (deb && index(suites, " " s " ")) { split(uris, u, /[ \t]+/); print u[1]; exit } }' "$f"
      done
    } | head -n 1
  )
  echo "${uri:-${fallback}}"
}

step "debian:12 base (debootstrap --variant=minbase bookworm, podman import)"
if pod image exists "${base_tag}"; then
  note "${base_tag} already in ${work_dir}/storage: reused"
else
  mirror=$(apt_mirror bookworm http://deb.debian.org/debian)
  security_mirror=$(apt_mirror bookworm-security http://deb.debian.org/debian-security)
  note "mirror ${mirror}, security ${security_mirror}"
  base_root="${work_dir}/base-root"
  rm -rf --one-file-system "${base_root}"
  debootstrap --variant=minbase bookworm "${base_root}" "${mirror}" > "${work_dir}/debootstrap.log" 2>&1 ||
    { tail -n 30 "${work_dir}/debootstrap.log" >&2; fail "debootstrap failed (log above)"; }
  grep -q " ${base_root}/" /proc/self/mounts && fail "debootstrap left mounts under ${base_root}"
  # The sources of Debian's own debian:12 image: the release, its updates and security.
  rm -f "${base_root}/etc/apt/sources.list"
  cat > "${base_root}/etc/apt/sources.list.d/debian.sources" << EOF
Types: deb
URIs: ${mirror}
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: ${security_mirror}
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
  rm -rf "${base_root}"/var/cache/apt/archives/*.deb "${base_root}"/var/lib/apt/lists/* \
    "${base_root}"/var/log/bootstrap.log
  tar --numeric-owner -C "${base_root}" -cf - . |
    pod import --quiet --change 'CMD ["bash"]' - "${base_tag}" > /dev/null
  rm -rf --one-file-system "${base_root}"
  note "imported ${base_tag}: $(pod image inspect --format '{{.Size}}' "${base_tag}") bytes"
fi

# ---------------------------------------------------------------------------------------------
# The build context.

# Lists the build context podman makes of DIR (with DIR/.dockerignore) into OUT, one path a line.
context_files() {
  local dir="$1" out="$2" dest
  dest=$(mktemp -d "${work_dir}/context.XXXXXX")
  printf 'FROM scratch\nCOPY . /\n' > "${dest}.Containerfile"
  pod build --quiet --pull=never --isolation chroot --network host -f "${dest}.Containerfile" \
    -t localhost/hbrb-context:check --output "type=local,dest=${dest}" "${dir}" > /dev/null ||
    fail "podman could not copy the build context of ${dir}"
  pod rmi localhost/hbrb-context:check > /dev/null
  (cd "${dest}" && find . -mindepth 1 ! -type d -printf '%P\n' | LC_ALL=C sort) > "${out}"
  rm -rf --one-file-system "${dest}" "${dest}.Containerfile"
}

step "build context (.dockerignore)"
# The patterns, on planted files.
planted="${work_dir}/planted"
rm -rf "${planted}"
mkdir -p "${planted}"
cp "${repo_root}/.dockerignore" "${planted}/"
excluded=(
  .git/HEAD build/CMakeCache.txt build-a/bin/hbrb_server build-fuzz/fuzz-run/artifacts/x/crash-1
  data/maps.hbrbdb data/maps.wal data/maps.wal.next data/maps.hbrbdb.tmp.12.3 maps.hbrbdb
  tests/place/x.wal crash-0a1b leak-0a1b timeout-0a1b oom-0a1b slow-unit-0a1b
  tests/fuzz/crash-77 fuzz-0.log corpus/recovery/0a1b src/hbrb/core/vocabulary.cc.swp
  src/hbrb/core/vocabulary.cc~ src/.#vocabulary.cc .vscode/settings.json .idea/workspace.xml
  .cache/clangd/index compile_commands.json sub/CMakeFiles/x.o sub/CMakeCache.txt
)
kept=(
  CMakeLists.txt src/hbrb/core/vocabulary.cc tests/fuzz/seeds/database/log.wal
  tests/fuzz/seeds/database/snapshot_v3.hbrbdb docker/Dockerfile scripts/make_default_vocab.sh
  docs/build-notes.md tests/data/corpus.txt
)
for f in "${excluded[@]}" "${kept[@]}"; do
  mkdir -p "$(dirname "${planted}/${f}")"
  echo "${f}" > "${planted}/${f}"
done
context_files "${planted}" "${work_dir}/planted.list"
printf '%s\n' .dockerignore "${kept[@]}" | LC_ALL=C sort > "${work_dir}/planted.expected"
if ! diff -u "${work_dir}/planted.expected" "${work_dir}/planted.list" > "${work_dir}/planted.diff"; then
  cat "${work_dir}/planted.diff" >&2
  fail ".dockerignore passes or drops the wrong planted files (- expected, + in the context)"
fi
note "planted files: ${#excluded[@]} kept out, ${#kept[@]} let in, as expected"
rm -rf "${planted}"

# The repository itself.
context_files "${repo_root}" "${work_dir}/context.list"
bad=$(grep -E '^(\.git/|build[^/]*/)|\.hbrbdb$|\.hbrbdb\.|\.wal$|\.wal\.|(^|/)(crash|leak|timeout|oom|slow-unit)-|\.sw[po]$|~$' \
  "${work_dir}/context.list" | grep -v '^tests/fuzz/seeds/' || true)
[ -z "${bad}" ] || fail "the build context holds files .dockerignore should drop:"$'\n'"${bad}"
if git -C "${repo_root}" rev-parse --git-dir > /dev/null 2>&1; then
  (cd "${repo_root}" && git ls-files -z | xargs -0 -r sh -c 'for f; do [ -e "$f" ] && printf "%s\n" "$f"; done' sh) |
    LC_ALL=C sort > "${work_dir}/tracked.list"
  lost=$(LC_ALL=C comm -23 "${work_dir}/tracked.list" "${work_dir}/context.list")
  [ -z "${lost}" ] || fail "files git tracks are missing from the build context:"$'\n'"${lost}"
  note "every one of the $(wc -l < "${work_dir}/tracked.list") tracked files is in the context"
else
  note "not a git checkout: the tracked-files comparison is skipped"
fi
context_kb=$(cd "${repo_root}" && xargs -d '\n' -a "${work_dir}/context.list" du -ck -- 2>/dev/null | tail -n 1 | cut -f1)
note "context: $(wc -l < "${work_dir}/context.list") files, ${context_kb} KiB"

# ---------------------------------------------------------------------------------------------
# The image.

build_dir="${repo_root}"
if [ -n "${git_ref}" ]; then
  build_dir="${work_dir}/source"
  rm -rf "${build_dir}"
  mkdir -p "${build_dir}"
  git -C "${repo_root}" archive --format=tar "${git_ref}" | tar -x -C "${build_dir}" ||
    fail "git archive ${git_ref} failed"
  note "building $(git -C "${repo_root}" rev-parse --short "${git_ref}") (git archive ${git_ref})"
fi

# Every line of the build's output with the second it came, to time the Dockerfile's steps.
stamp_lines() {
  local line
  while IFS= read -r line; do printf '%(%s)T %s\n' -1 "${line}"; done
}

step "podman build docker/Dockerfile"
if [ "${no_build}" = 1 ]; then
  pod image exists "${image_tag}" || fail "--no-build: ${work_dir} holds no ${image_tag}"
  note "--no-build: testing the ${image_tag} built earlier"
else
  build_args=()
  [ -n "${jobs}" ] && build_args+=(--build-arg "HBRB_BUILD_JOBS=${jobs}")
  if ! pod build --format docker --pull=never --isolation chroot --network host \
        "${build_args[@]}" -f "${build_dir}/docker/Dockerfile" -t "${image_tag}" "${build_dir}" 2>&1 |
        stamp_lines > "${work_dir}/build.log"; then
    tail -n 40 "${work_dir}/build.log" >&2
    fail "podman build failed (the end of its log is above)"
  fi
  # Each STEP with the seconds until the next one (the build's end closes the last).
  awk -v end="$(date +%s)" '
    function flush(t) { if (name != "") printf "    %5d s  %s\n", t - start, substr(name, 1, 110) }
    { t = $1; sub(/^[0-9]+ /, "") }
    /^\[[0-9]+\/[0-9]+\] STEP [0-9]+\/[0-9]+: / || /^STEP [0-9]+\/[0-9]+: / { flush(t); name = $0; start = t }
    END { flush(end) }' "${work_dir}/build.log"
  grep -E '^[0-9]+ (make_default_vocab|install_deps):' "${work_dir}/build.log" | cut -d' ' -f2- |
    cut -c1-150 | sed 's/^/    /'
  cut -d' ' -f2- "${work_dir}/build.log" | grep -i 'warn' |
    grep -v -i -e 'debconf' -e 'apt does not have a stable' | sed 's/^/    build warning: /' |
    head -n 20 || true
fi
image_bytes=$(pod image inspect --format '{{.Size}}' "${image_tag}")
note "image ${image_tag}: $((image_bytes / 1024 / 1024)) MiB ($(pod image inspect --format '{{len .RootFS.Layers}}' "${image_tag}") layers)"

step "image configuration"
# One value of the image's configuration (a list: one element a line; the newline podman ends
# its output with is dropped).
inspect() { pod image inspect --format "$1" "${image_tag}" | sed '${/^$/d}'; }
mapfile -t entrypoint < <(inspect '{{range .Config.Entrypoint}}{{println .}}{{end}}')
mapfile -t command < <(inspect '{{range .Config.Cmd}}{{println .}}{{end}}')
mapfile -t image_env < <(inspect '{{range .Config.Env}}{{println .}}{{end}}')
mapfile -t healthcheck < <(inspect '{{if .Config.Healthcheck}}{{range .Config.Healthcheck.Test}}{{println .}}{{end}}{{end}}')
image_user=$(inspect '{{.Config.User}}')
image_workdir=$(inspect '{{.Config.WorkingDir}}')
note "entrypoint: ${entrypoint[*]}"
note "command:    ${command[*]}"
note "user:       ${image_user:-root}, working directory ${image_workdir:-/}"
note "health:     ${healthcheck[*]:-none}"
note "env:        ${image_env[*]:-none}"
[ ${#entrypoint[@]} -gt 0 ] || fail "the image has no entrypoint"
[ ${#command[@]} -gt 0 ] || fail "the image has no default command"
[ -n "${image_user}" ] && [ "${image_user}" != root ] && [ "${image_user}" != 0 ] ||
  fail "the image runs as root"
[ ${#healthcheck[@]} -ge 2 ] || fail "the image has no HEALTHCHECK (built without --format docker?)"
case "${healthcheck[0]}" in
  CMD) healthcheck=("${healthcheck[@]:1}") ;;
  CMD-SHELL) healthcheck=(/bin/sh -c "${healthcheck[1]}") ;;
  *) fail "health check '${healthcheck[*]}' is neither CMD nor CMD-SHELL" ;;
esac
vocab_path=""
for ((i = 0; i < ${#command[@]} - 1; i++)); do
  [ "${command[$i]}" = --vocab ] && vocab_path="${command[$((i + 1))]}"
done
[ -n "${vocab_path}" ] || fail "the default command names no --vocab"

step "export the root filesystem (podman create, podman export)"
rootfs="${work_dir}/rootfs"
rm -rf --one-file-system "${rootfs}"
mkdir -p "${rootfs}"
pod create --no-healthcheck --name "${container_name}" "${image_tag}" > /dev/null || fail "podman create failed"
pod export "${container_name}" | tar --numeric-owner -x -C "${rootfs}" || fail "podman export failed"
pod rm "${container_name}" > /dev/null
note "$(du -sm "${rootfs}" | cut -f1) MiB in ${rootfs}"

# The image's user and home, resolved in the image's own /etc/passwd.
user_name="${image_user%%:*}"
group_part=""
[[ "${image_user}" == *:* ]] && group_part="${image_user#*:}"
if [[ "${user_name}" =~ ^[0-9]+$ ]]; then
  passwd_line=$(awk -F: -v u="${user_name}" '$3 == u' "${rootfs}/etc/passwd" | head -n 1)
else
  passwd_line=$(awk -F: -v u="${user_name}" '$1 == u' "${rootfs}/etc/passwd" | head -n 1)
fi
[ -n "${passwd_line}" ] || fail "user '${user_name}' is not in the image's /etc/passwd"
uid=$(cut -d: -f3 <<< "${passwd_line}")
gid=$(cut -d: -f4 <<< "${passwd_line}")
home=$(cut -d: -f6 <<< "${passwd_line}")
if [ -n "${group_part}" ]; then
  if [[ "${group_part}" =~ ^[0-9]+$ ]]; then gid="${group_part}"; else
    gid=$(awk -F: -v g="${group_part}" '$1 == g { print $3 }' "${rootfs}/etc/group")
  fi
fi
[ "${uid}" != 0 ] || fail "the image's user '${image_user}' is root"
note "image user ${image_user}: uid ${uid}, gid ${gid}, home ${home}"

# Docker's environment for a process: the image's variables, PATH's default and HOME.
run_env=("${image_env[@]}")
printf '%s\n' "${run_env[@]}" | grep -q '^PATH=' ||
  run_env+=("PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin")
printf '%s\n' "${run_env[@]}" | grep -q '^HOME=' || run_env+=("HOME=${home}")
# Runs a command in the image as its user, in its working directory. Extra VAR=value words
# before the command are added to the environment.
in_image() {
  chroot --userspec="${uid}:${gid}" --groups="${gid}" "${rootfs}" \
    /usr/bin/env -i -C "${image_workdir:-/}" "${run_env[@]}" "$@"
}
in_image_root() { chroot "${rootfs}" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin "$@"; }

step "image contents"
for program in hbrb_server hbrb_client hbrb_train hbrb_convert hbrb_inspect hbrb_healthcheck; do
  [ -x "${rootfs}/usr/local/bin/${program}" ] || fail "/usr/local/bin/${program} is not in the image"
done
[ -s "${rootfs}${vocab_path}" ] || fail "the default vocabulary ${vocab_path} is not in the image"
for program in hbrb_server hbrb_client hbrb_train hbrb_convert hbrb_inspect; do
  libs=$(in_image_root ldd "/usr/local/bin/${program}") || fail "ldd ${program} failed"
  if grep -q 'not found' <<< "${libs}"; then
    fail "${program} misses shared libraries in the image:"$'\n'"$(grep 'not found' <<< "${libs}")"
  fi
done
note "the five programs find every shared library they need"
packages=$(in_image_root dpkg-query -W -f '${Package}\n')
tooling=$(grep -E '^(gcc|g\+\+|cpp|clang|llvm|lld|cmake|ninja-build|make|binutils|libgtest|libgmock|googletest|libbenchmark|nginx|nginx-.*|python[0-9.]*|python3-.*)(-[0-9.]+)?$|-dev$' <<< "${packages}" || true)
[ -z "${tooling}" ] || fail "build or test tooling in the runtime image:"$'\n'"${tooling}"
for tool in cc gcc g++ c++ clang cmake ninja make python3 nginx; do
  [ ! -e "${rootfs}/usr/bin/${tool}" ] || fail "/usr/bin/${tool} is in the runtime image"
done
note "$(wc -l <<< "${packages}") Debian packages; no compiler, build tool, test framework, nginx or Python"
mkdir -p "${rootfs}/tmp/hbrb-test"
chown "${uid}:${gid}" "${rootfs}/tmp/hbrb-test"
inspect_out=$(in_image hbrb_inspect "${vocab_path}") || fail "hbrb_inspect ${vocab_path} failed"
vocab_checksum=$(awk '$1 == "checksum:" { print $2 }' <<< "${inspect_out}")
vocab_k=$(awk '$1 == "k:" { print $2 }' <<< "${inspect_out}")
vocab_L=$(awk '$1 == "L:" { print $2 }' <<< "${inspect_out}")
[[ "${vocab_checksum}" =~ ^[0-9a-f]{8}$ ]] || fail "hbrb_inspect printed no checksum:"$'\n'"${inspect_out}"
note "hbrb_inspect: k ${vocab_k}, L ${vocab_L}, checksum ${vocab_checksum}"
convert_out=$(in_image hbrb_convert "${vocab_path}" /tmp/hbrb-test/default.txt) ||
  fail "hbrb_convert failed: ${convert_out}"
converted=$(in_image hbrb_inspect /tmp/hbrb-test/default.txt) || fail "hbrb_inspect of the converted file failed"
grep -q '^format: orbslam-txt' <<< "${converted}" || fail "hbrb_convert did not write ORB-SLAM text:"$'\n'"${converted}"
[ "$(awk '$1 == "words:" { print $2 }' <<< "${converted}")" = "$(awk '$1 == "words:" { print $2 }' <<< "${inspect_out}")" ] ||
  fail "the converted vocabulary has another number of words"
note "hbrb_convert wrote ORB-SLAM text with the same words; hbrb_train: $(in_image hbrb_train --version)"

# ---------------------------------------------------------------------------------------------
# The server from the image.

step "mounts for the chroot (/proc, /dev)"
mount -t proc proc "${rootfs}/proc" && mounted+=("${rootfs}/proc") || fail "mounting /proc failed"
mount --bind /dev "${rootfs}/dev" && mounted+=("${rootfs}/dev") || fail "bind-mounting /dev failed"
note "mounted ${mounted[*]}"

# A loopback port nothing listens on (TCP over IPv4 and IPv6).
free_port() {
  local used port line
  used=" "
  for line in $(awk 'NR > 1 && $4 == "0A" { split($2, a, ":"); print a[2] }' /proc/net/tcp /proc/net/tcp6 2>/dev/null); do
    used+="$((16#${line})) "
  done
  for _ in $(seq 1 200); do
    port=$((20000 + RANDOM % 30000))
    [[ "${used}" == *" ${port} "* ]] || { echo "${port}"; return; }
  done
  fail "no free port found"
}

# Starts ENTRYPOINT + CMD (+ extra arguments), --listen pointed at 127.0.0.1:PORT.
start_server() {
  local port="$1" log="$2"
  shift 2
  local args=() i replaced=0
  for ((i = 0; i < ${#command[@]}; i++)); do
    if [ "${command[$i]}" = --listen ] && [ $((i + 1)) -lt ${#command[@]} ]; then
      args+=(--listen "127.0.0.1:${port}"); i=$((i + 1)); replaced=1
    elif [[ "${command[$i]}" == --listen=* ]]; then
      args+=("--listen=127.0.0.1:${port}"); replaced=1
    else
      args+=("${command[$i]}")
    fi
  done
  [ "${replaced}" = 1 ] || args+=(--listen "127.0.0.1:${port}")
  args+=("$@")
  note "starting: ${entrypoint[*]} ${args[*]}"
  # exec all the way down (chroot, env, the server): $! is the server itself.
  (exec chroot --userspec="${uid}:${gid}" --groups="${gid}" "${rootfs}" \
    /usr/bin/env -i -C "${image_workdir:-/}" "${run_env[@]}" "${entrypoint[@]}" "${args[@]}" \
    > "${log}" 2>&1) &
  server_pid=$!
}

# Waits until PROBE... exits 0 (the server is up), or fails when the server exits or 60 s pass.
wait_for_server() {
  local log="$1"
  shift
  local deadline=$((SECONDS + 60))
  while ! "$@" > /dev/null 2>&1; do
    if ! kill -0 "${server_pid}" 2>/dev/null; then
      wait "${server_pid}"; local status=$?
      server_pid=""
      cat "${log}" >&2
      fail "the server exited with status ${status} before answering (its log is above)"
    fi
    [ "${SECONDS}" -lt "${deadline}" ] || { cat "${log}" >&2; fail "the server did not answer within 60 s"; }
    sleep 0.3
  done
}

# SIGTERM, then the server must exit with status 0 within 30 s.
stop_server() {
  local log="$1" status
  kill -TERM "${server_pid}"
  local deadline=$((SECONDS + 30))
  while kill -0 "${server_pid}" 2>/dev/null; do
    [ "${SECONDS}" -lt "${deadline}" ] || { cat "${log}" >&2; fail "the server ignored SIGTERM for 30 s"; }
    sleep 0.2
  done
  status=0
  wait "${server_pid}" || status=$?
  server_pid=""
  [ "${status}" -eq 0 ] || { cat "${log}" >&2; fail "the server exited with status ${status} after SIGTERM"; }
  note "SIGTERM: the server exited with status 0"
}

# Real images for transform: the image's or this machine's opencv-doc samples, or the shared data.
images=()
for dir in "${rootfs}/usr/share/doc/opencv-doc/examples/data" /usr/share/doc/opencv-doc/examples/data; do
  for name in graf1.png box_in_scene.png; do
    [ -f "${dir}/${name}" ] && images+=("${dir}/${name}")
  done
  [ ${#images[@]} -gt 0 ] && break
done
if [ ${#images[@]} -eq 0 ] && [ -d "${repo_root}/../shared/data" ]; then
  mapfile -t images < <(find "${repo_root}/../shared/data" -type f \( -name '*.png' -o -name '*.jpg' \) |
    LC_ALL=C sort | head -n 2)
fi
[ ${#images[@]} -gt 0 ] ||
  fail "no real image found (opencv-doc's examples/data here or ../shared/data); install opencv-doc"
image_names=()
for image in "${images[@]}"; do
  cp "${image}" "${rootfs}/tmp/hbrb-test/"
  image_names+=("/tmp/hbrb-test/$(basename "${image}")")
done
chown -R "${uid}:${gid}" "${rootfs}/tmp/hbrb-test"

step "server from the image, plaintext: health check, health, info, transform, SIGTERM"
port=$(free_port)
log="${work_dir}/server.log"
start_server "${port}" "${log}"
client=(in_image hbrb_client --server "127.0.0.1:${port}" --deadline-ms 10000)
wait_for_server "${log}" in_image hbrb_client --server "127.0.0.1:${port}" --deadline-ms 1000 \
  --max-attempts 1 health
note "answering on 127.0.0.1:${port} (pid ${server_pid}, uid $(awk '/^Uid:/ { print $2 }' "/proc/${server_pid}/status"))"
[ "$(awk '/^Uid:/ { print $2 }' "/proc/${server_pid}/status")" = "${uid}" ] ||
  fail "the server does not run as uid ${uid}"

in_image "HBRB_HEALTH_SERVER=127.0.0.1:${port}" "${healthcheck[@]}" ||
  fail "the image's health check (${healthcheck[*]}) failed against the plaintext server"
note "health check (${healthcheck[*]}): exit 0"
"${client[@]}" health || fail "hbrb_client health failed"
note "hbrb_client health: exit 0"

info=$("${client[@]}" info) || fail "hbrb_client info failed"
sed 's/^/      /' <<< "${info}"
grep -q "^source  *${vocab_path}\$" <<< "${info}" || fail "info names another source than ${vocab_path}"
grep -q "^k, L  *${vocab_k}, ${vocab_L}\$" <<< "${info}" || fail "info reports another k, L than hbrb_inspect"
grep -q "^checksum  *${vocab_checksum}\$" <<< "${info}" ||
  fail "info reports another checksum than hbrb_inspect (${vocab_checksum})"

transform=$("${client[@]}" transform "${image_names[@]}") || fail "hbrb_client transform failed"
sed 's/^/      /' <<< "${transform}"
[ "$(wc -l <<< "${transform}")" -eq ${#image_names[@]} ] || fail "transform printed another number of lines than images"
for name in "${image_names[@]}"; do
  line=$(grep -F "${name}: " <<< "${transform}") || fail "transform printed nothing for ${name}"
  [[ "${line}" =~ :\ ([0-9]+)\ descriptors,\ ([0-9]+)\ words\ \(vocabulary\ ([0-9a-f]{8})\)$ ]] ||
    fail "transform line not understood: ${line}"
  [ "${BASH_REMATCH[1]}" -ge 100 ] || fail "${name}: only ${BASH_REMATCH[1]} ORB descriptors"
  [ "${BASH_REMATCH[2]}" -ge 10 ] || fail "${name}: only ${BASH_REMATCH[2]} words"
  [ "${BASH_REMATCH[3]}" = "${vocab_checksum}" ] || fail "${name}: transformed by vocabulary ${BASH_REMATCH[3]}"
done
stop_server "${log}"
grep -q -i 'listening\|serving' "${log}" && note "server log: $(grep -i -m 1 'listening\|serving' "${log}" | cut -c1-140)"

step "server from the image on TLS: health check with and without HBRB_TLS_CA"
tls_dir="${rootfs}/tmp/hbrb-test/tls"
mkdir -p "${tls_dir}"
openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj "/CN=hbrb.test" \
  -addext "subjectAltName=DNS:hbrb.test" -keyout "${tls_dir}/server.key" \
  -out "${tls_dir}/server.pem" > /dev/null 2>&1 || fail "openssl could not make a certificate"
chown -R "${uid}:${gid}" "${tls_dir}"
chmod 0600 "${tls_dir}/server.key"
port=$(free_port)
log="${work_dir}/server-tls.log"
start_server "${port}" "${log}" --tls-cert /tmp/hbrb-test/tls/server.pem --tls-key /tmp/hbrb-test/tls/server.key
tls_env=("HBRB_HEALTH_SERVER=127.0.0.1:${port}" HBRB_TLS_CA=/tmp/hbrb-test/tls/server.pem
  HBRB_TLS_SERVER_NAME=hbrb.test)
wait_for_server "${log}" in_image "${tls_env[@]}" "${healthcheck[@]}"
note "health check with ${tls_env[*]:1}: exit 0"
if in_image "HBRB_HEALTH_SERVER=127.0.0.1:${port}" "${healthcheck[@]}" > "${work_dir}/plain.out" 2>&1; then
  fail "a plaintext health check passed against the TLS server"
fi
note "health check without HBRB_TLS_*: fails as it must ($(head -n 1 "${work_dir}/plain.out" | cut -c1-100))"
tls_info=$(in_image hbrb_client --server "127.0.0.1:${port}" --tls-ca /tmp/hbrb-test/tls/server.pem \
  --tls-server-name hbrb.test info) || fail "info over TLS failed"
grep -q "^checksum  *${vocab_checksum}\$" <<< "${tls_info}" || fail "info over TLS reports another checksum"
note "hbrb_client --tls-ca ... info: checksum ${vocab_checksum}"
stop_server "${log}"

finish_step
echo
echo "container_test: PASSED (image ${image_tag}, $((image_bytes / 1024 / 1024)) MiB)"
exit 0
}
