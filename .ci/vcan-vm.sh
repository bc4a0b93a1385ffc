#!/usr/bin/env bash
# Run a command inside a throw-away qemu VM with a stock Debian kernel in which SocketCAN works
# and vcan0 is up. This machine's kernel has no CAN (see docs/protocols/socketcan-in-a-vm.md):
# the VM boots Debian's packaged kernel under qemu (KVM where usable, TCG otherwise), mounts the
# host's / read-only over 9p, shares the current directory read-write, chroots into the host
# and runs the command. The exit status of the command is the script's; 125 means the VM failed.
#
#   usage: .ci/vcan-vm.sh CMD [ARGS...]
#   env:   VCAN_VM_CACHE (/tmp/shaftcal-vcan-vm)  VCAN_VM_TIMEOUT (600 s)  VCAN_VM_MEM (1024 MiB)
set -euo pipefail

cache=${VCAN_VM_CACHE:-/tmp/shaftcal-vcan-vm}
timeout_s=${VCAN_VM_TIMEOUT:-600}
mem=${VCAN_VM_MEM:-1024}
[ $# -gt 0 ] || { echo "usage: $0 CMD [ARGS...]" >&2; exit 2; }
mkdir -p "$cache"

need_packages() {
    local missing=()
    command -v qemu-system-x86_64 >/dev/null || missing+=(qemu-system-x86)
    dpkg -s busybox-static >/dev/null 2>&1 || missing+=(busybox-static)
    command -v xz >/dev/null || missing+=(xz-utils)
    if [ ${#missing[@]} -gt 0 ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    fi
}

kernel_package() {
    apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}'
}

build_image() {
    need_packages
    local pkg work kver mods
    pkg=$(kernel_package)
    if [ -z "$pkg" ]; then apt-get update -qq; pkg=$(kernel_package); fi
    [ -n "$pkg" ] || { echo "vcan-vm: cannot resolve linux-image-amd64" >&2; exit 125; }
    work=$(mktemp -d "$cache/build.XXXXXX")
    (cd "$work" && apt-get download -q "$pkg" >/dev/null 2>&1)
    dpkg -x "$work"/*.deb "$work/root"
    kver=$(ls "$work/root/lib/modules")
    mods=$work/root/lib/modules/$kver
    # Boot the uncompressed ELF through its PVH entry: decompressing inside a TCG guest is slow.
    local at
    at=$(grep -abo $'\xfd7zXZ\x00' "$work/root/boot/vmlinuz-$kver" | head -1 | cut -d: -f1)
    tail -c +$((at + 1)) "$work/root/boot/vmlinuz-$kver" | xz -dc > "$work/vmlinux" 2>/dev/null || true
    [ "$(head -c 4 "$work/vmlinux" | tail -c 3)" = ELF ] || { echo "vcan-vm: no vmlinux" >&2; exit 125; }
    # The .deb ships no modules.dep (its postinst makes it): busybox depmod does the job.
    busybox depmod -b "$work/root" "$kver"
    local ir=$work/initrd
    mkdir -p "$ir"/{bin,sbin,usr/bin,usr/sbin,dev,proc,sys,host,lib/modules/$kver}
    cp /bin/busybox "$ir/bin/busybox"
    local boot_mods="virtio_pci 9pnet_virtio 9p vcan can-raw"
    # The closure of the wanted modules over modules.dep, copied into the initramfs.
    awk -v want="$boot_mods can-bcm" '
        { k = $1; sub(":$", "", k); n = split(k, p, "/"); b = p[n]; sub(/\.ko.*$/, "", b)
          dep[k] = ""; for (i = 2; i <= NF; i++) dep[k] = dep[k] " " $i; path[b] = k }
        END { n = split(want, w, " "); for (i = 1; i <= n; i++) todo[++t] = path[w[i]]
              while (t > 0) { x = todo[t--]; if (x == "" || (x in done)) continue; done[x] = 1; print x
                              m = split(dep[x], d, " "); for (j = 1; j <= m; j++) todo[++t] = d[j] } }' \
        "$mods/modules.dep" | while read -r f; do
            mkdir -p "$ir/lib/modules/$kver/$(dirname "$f")"
            cp "$mods/$f" "$ir/lib/modules/$kver/$f"
        done
    cp "$mods/modules.builtin" "$mods/modules.order" "$ir/lib/modules/$kver/"
    busybox depmod -b "$ir" "$kver"
    echo "$boot_mods" > "$ir/modules.list"
    cat > "$ir/init" <<'INIT'
#!/bin/busybox sh
/bin/busybox --install -s
export PATH=/usr/sbin:/usr/bin:/sbin:/bin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
fail() { echo "vcan-vm: $*"; poweroff -f; }
for arg in $(cat /proc/cmdline); do case $arg in
    vm.work=*) WORK=${arg#*=};; vm.job=*) JOB=${arg#*=};;
esac; done
for m in $(cat /modules.list); do modprobe "$m" || fail "modprobe $m"; done
ip link set lo up
ip link add dev vcan0 type vcan && ip link set vcan0 up || fail "vcan0"
opts=trans=virtio,version=9p2000.L,msize=512000
mount -t 9p -o $opts,ro,cache=loose hostroot /host || fail "9p host root"
mount -t proc proc /host/proc; mount -t sysfs sys /host/sys; mount -t devtmpfs dev /host/dev
mkdir -p /host/dev/pts /host/dev/shm; mount -t devpts devpts /host/dev/pts; mount -t tmpfs tmpfs /host/dev/shm
mount -t tmpfs tmpfs /host/tmp; mount -t tmpfs tmpfs /host/run
mkdir -p "/host$WORK" && mount -t 9p -o $opts work "/host$WORK" || fail "9p work"
mkdir -p "/host$JOB" && mount -t 9p -o $opts job "/host$JOB" || fail "9p job"
chroot /host /bin/bash -c 'set -a; . "$0/env"; set +a; cd "$1" && exec /bin/bash "$0/cmd"' "$JOB" "$WORK"
echo $? > "/host$JOB/rc"
sync; umount "/host$JOB" "/host$WORK" 2>/dev/null
poweroff -f
INIT
    chmod +x "$ir/init"
    (cd "$ir" && find . | busybox cpio -o -H newc 2>/dev/null | gzip -1) > "$work/initrd.gz"
    mv "$work/vmlinux" "$cache/vmlinux"
    mv "$work/initrd.gz" "$cache/initrd.gz"
    rm -rf "$work"
}

exec 9>"$cache/.lock"
flock 9
{ [ -s "$cache/vmlinux" ] && [ -s "$cache/initrd.gz" ]; } || build_image
flock -u 9

accel=(-accel tcg -cpu max)
# A /dev/kvm without vmx/svm (a nested PVM hypervisor, as here) cannot run a stock kernel.
if [ -w /dev/kvm ] && grep -qwE 'vmx|svm' /proc/cpuinfo; then accel=(-accel kvm -cpu host); fi

job=$(mktemp -d "$cache/job.XXXXXX")
trap 'rm -rf "$job"' EXIT
export -p | sed -e 's/^declare -x /export /' \
    | grep -vE '^export (PWD|OLDPWD|SHLVL|_|BASHOPTS|SHELLOPTS|EUID|UID|PPID)(=|$)' > "$job/env" || true
printf '%q ' "$@" > "$job/cmd"; echo >> "$job/cmd"
work=$(pwd -P)

timeout -k 5 "$timeout_s" qemu-system-x86_64 "${accel[@]}" -m "$mem" -smp 1 \
    -nodefaults -display none -serial stdio -net none -no-reboot \
    -kernel "$cache/vmlinux" -initrd "$cache/initrd.gz" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 mitigations=off cryptomgr.notests rdinit=/init vm.work=$work vm.job=$job" \
    -fsdev local,id=r,path=/,security_model=none,readonly=on,multidevs=remap -device virtio-9p-pci,fsdev=r,mount_tag=hostroot,disable-legacy=on \
    -fsdev local,id=w,path="$work",security_model=none,multidevs=remap -device virtio-9p-pci,fsdev=w,mount_tag=work,disable-legacy=on \
    -fsdev local,id=j,path="$job",security_model=none -device virtio-9p-pci,fsdev=j,mount_tag=job,disable-legacy=on \
    < /dev/null | sed -u 's/\r$//' || true

if [ -s "$job/rc" ]; then exit "$(cat "$job/rc")"; fi
echo "vcan-vm: the VM ended without an exit status (boot failure or timeout)" >&2
exit 125
