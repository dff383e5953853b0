"""The CPUs a control group allows (softobs.cgroups): v1, v2 and hybrid trees, in files.

Each case is a mount table, a groups file and the control files, written under tmp_path
as Linux shows them (``/proc/self/mountinfo``, ``/proc/self/cgroup``, ``/sys/fs/cgroup``).
"""

from __future__ import annotations

import pytest

from softobs.cgroups import cpu_limit


def _escaped(path: str) -> str:
    """Escape a path as the mount table does (backslash, tab, newline, space: octal)."""
    for c in "\\\t\n ":
        path = path.replace(c, f"\\{ord(c):03o}")
    return path


def _system(tmp_path, mounts, groups, files):
    """Write a mount table, a groups file and control files; return their two paths.

    ``mounts``: (type, root as the table writes it, folder under tmp_path, super options,
    optional fields) for each mount; the optional fields default to one, ``shared:N``.
    """
    base = tmp_path / "fs"
    lines = []
    for k, (kind, root, folder, options, *optional) in enumerate(mounts):
        tags = optional[0] if optional else f"shared:{k}"
        line = f"{30 + k} 23 0:{40 + k} {root} {_escaped(str(base / folder))} rw,relatime"
        lines.append(f"{line} {tags} - {kind} {kind} rw,{options}".replace("  ", " "))
        (base / folder).mkdir(parents=True, exist_ok=True)
    for rel, content in files.items():
        (base / rel).parent.mkdir(parents=True, exist_ok=True)
        (base / rel).write_bytes(content if isinstance(content, bytes) else content.encode())
    info, cg = tmp_path / "mountinfo", tmp_path / "cgroup"
    info.write_text("".join(f"{line}\n" for line in lines))
    cg.write_bytes(groups if isinstance(groups, bytes) else groups.encode())
    return str(info), str(cg)


V2 = [("cgroup2", "/", "cg", "nsdelegate")]
V1 = [("cgroup", "/", "cg/cpu,cpuacct", "cpu,cpuacct")]

#: id -> (mounts, groups file, control files, whole CPUs allowed)
CASES = {
    "v2 no file": (V2, "0::/\n", {}, None),
    "v2 unlimited": (V2, "0::/\n", {"cg/cpu.max": "max 100000\n"}, None),
    "v2 namespace, 2 CPUs": (V2, "0::/\n", {"cg/cpu.max": "200000 100000\n"}, 2),
    "v2 1.5 CPUs round up": (V2, "0::/\n", {"cg/cpu.max": "150000 100000\n"}, 2),
    "v2 at least 1": (V2, "0::/\n", {"cg/cpu.max": "5000 100000\n"}, 1),
    "v2 a parent's limit": (V2, "0::/user.slice/job\n", {
        "cg/user.slice/job/cpu.max": "max 100000", "cg/user.slice/cpu.max": "300000 100000"}, 3),
    "v2 the smallest": (V2, "0::/a/b\n", {"cg/a/b/cpu.max": "400000 100000",
                                          "cg/a/cpu.max": "800000 100000"}, 4),
    # a container without its own namespace: the host's path, the mount shows its group
    "v2 container view": ([("cgroup2", "/system.slice/docker-x.scope", "cg", "")],
                          "0::/system.slice/docker-x.scope\n",
                          {"cg/cpu.max": "100000 100000"}, 1),
    "v2 another subtree": ([("cgroup2", "/system.slice/other", "cg", "")],
                           "0::/system.slice/docker-x.scope\n", {"cg/cpu.max": "100000 100000"},
                           None),
    "v2 leaves its tree": (V2, "0::/../sibling\n", {"cg/sibling/cpu.max": "100000 100000"},
                           None),
    "v1 the group": (V1, "4:cpu,cpuacct:/docker/x\n3:cpuset:/\n", {
        "cg/cpu,cpuacct/docker/x/cpu.cfs_quota_us": "250000\n",
        "cg/cpu,cpuacct/docker/x/cpu.cfs_period_us": "100000\n"}, 3),
    "v1 a parent's limit": (V1, "4:cpu,cpuacct:/slice/job\n", {
        "cg/cpu,cpuacct/slice/job/cpu.cfs_quota_us": "-1",
        "cg/cpu,cpuacct/slice/job/cpu.cfs_period_us": "100000",
        "cg/cpu,cpuacct/slice/cpu.cfs_quota_us": "200000",
        "cg/cpu,cpuacct/slice/cpu.cfs_period_us": "100000"}, 2),
    "v1 container view": ([("cgroup", "/docker/x", "cg/cpu", "cpu")], "2:cpu:/docker/x\n", {
        "cg/cpu/cpu.cfs_quota_us": "100000", "cg/cpu/cpu.cfs_period_us": "100000"}, 1),
    "v1 unlimited": (V1, "4:cpu,cpuacct:/\n", {"cg/cpu,cpuacct/cpu.cfs_quota_us": "-1",
                                                "cg/cpu,cpuacct/cpu.cfs_period_us": "100000"},
                     None),
    "v1 not the cpu controller": ([("cgroup", "/", "cg/cpuacct", "cpuacct")], "2:cpuacct:/\n", {
        "cg/cpuacct/cpu.cfs_quota_us": "100000", "cg/cpuacct/cpu.cfs_period_us": "100000"},
        None),
    # hybrid: cpu on v1, an empty v2 tree beside it (this is how systemd's hybrid mode looks)
    "hybrid": ([("cgroup", "/", "cg/cpu", "cpu"), ("cgroup2", "/", "cg/unified", "")],
               "1:cpu:/\n0::/\n", {"cg/cpu/cpu.cfs_quota_us": "300000",
                                   "cg/cpu/cpu.cfs_period_us": "100000"}, 3),
    "a space in the mount point": ([("cgroup2", "/", "my cg", "")], "0::/\n",
                                   {"my cg/cpu.max": "200000 100000"}, 2),
    "a tab and a backslash": ([("cgroup2", "/", "c\tg\\x", "")], "0::/\n",
                              {"c\tg\\x/cpu.max": "300000 100000"}, 3),
    "an escaped root": ([("cgroup2", "/my\\040job", "cg", "")], "0::/my job/inner\n",
                        {"cg/inner/cpu.max": "max 100000", "cg/cpu.max": "100000 100000"}, 1),
    "no optional field": ([("cgroup2", "/", "cg", "", "")], "0::/\n",
                          {"cg/cpu.max": "200000 100000"}, 2),
    "three optional fields": ([("cgroup2", "/", "cg", "", "shared:1 master:2 propagate_from:3")],
                              "0::/\n", {"cg/cpu.max": "200000 100000"}, 2),
    # the container's own group mounted, the process in a group below it
    "v2 container view, a subgroup": ([("cgroup2", "/system.slice/docker-x.scope", "cg", "")],
                                      "0::/system.slice/docker-x.scope/inner\n",
                                      {"cg/inner/cpu.max": "max 100000",
                                       "cg/cpu.max": "200000 100000"}, 2),
    # the hierarchy mounted twice: whole, and a subtree (a bind mount); each shows a limit
    "two mounts": ([("cgroup2", "/", "all", ""), ("cgroup2", "/sub", "part", "")],
                   "0::/sub/job\n", {"all/cpu.max": "800000 100000",
                                       "all/sub/cpu.max": "600000 100000",
                                       "part/job/cpu.max": "500000 100000"}, 5),
    "a mount outside the namespace": ([("cgroup2", "/..", "cg", "")], "0::/\n",
                                      {"cg/cpu.max": "100000 100000"}, None),
}

#: contents that must give no limit and no exception
ODD = {
    "garbage": (V2, "0::/\n", {"cg/cpu.max": "garbage\n"}),
    "one word": (V2, "0::/\n", {"cg/cpu.max": "100000\n"}),
    "zero period": (V2, "0::/\n", {"cg/cpu.max": "100000 0\n"}),
    "not UTF-8 group": (V2, b"0::/\xff\xfe\n", {}),
    "not UTF-8 cpu.max": (V2, "0::/\n", {"cg/cpu.max": b"\xff\xfe 100000\n"}),
    "thousands of digits": (V2, "0::/\n", {"cg/cpu.max": "9" * 5000 + " 100000\n"}),
    "more digits than 64 bits": (V2, "0::/\n", {"cg/cpu.max": "1" + "0" * 19 + " 100000"}),
    "a NUL in the path": (V2, "0::/a\x00b\n", {}),
    "unicode digits": (V2, "0::/\n", {"cg/cpu.max": "\u0662\u0660\u0660 \u0661\u0660\n"}),
    "superscripts": (V2, "0::/\n", {"cg/cpu.max": "\u00b2\u00b2 100000\n"}),
    "underscores": (V2, "0::/\n", {"cg/cpu.max": "200_000 100_000\n"}),
    "a signed quota": (V2, "0::/\n", {"cg/cpu.max": "+200000 100000\n"}),
    "a line longer than any real one": (V2, "0::/\n", {"cg/cpu.max": "1" * (1 << 17)}),
    "no groups": (V2, "", {"cg/cpu.max": "100000 100000"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_cpu_limit_of_the_control_groups(tmp_path, case):
    mounts, groups, files, expected = CASES[case]
    assert cpu_limit(*_system(tmp_path, mounts, groups, files)) == expected


def test_whole_cpus_are_counted_in_integers(tmp_path):
    """A period and one microsecond is 2 CPUs, where a float division would give 1."""
    period = 10**18
    info, cg = _system(tmp_path, V2, "0::/\n", {"cg/cpu.max": f"{period + 1} {period}"})
    assert float(period + 1) / period == 1.0
    assert cpu_limit(info, cg) == 2


def test_this_machine_gives_no_limit_or_whole_cpus():
    """On the real files: None, or a whole number of CPUs of at least 1."""
    got = cpu_limit()
    assert got is None or (isinstance(got, int) and got >= 1)


@pytest.mark.parametrize("case", sorted(ODD))
def test_odd_contents_set_no_limit(tmp_path, case):
    mounts, groups, files = ODD[case]
    assert cpu_limit(*_system(tmp_path, mounts, groups, files)) is None


def test_missing_files_set_no_limit(tmp_path):
    assert cpu_limit(str(tmp_path / "no-mountinfo"), str(tmp_path / "no-cgroup")) is None


def test_a_long_mount_table_is_read_a_line_at_a_time(tmp_path):
    """No large block: one, once freed, would change glibc's thresholds for the process."""
    import tracemalloc

    mounts = [("tmpfs", "/", f"m{k}", "size=1k") for k in range(6000)] + V2
    info, cg = _system(tmp_path, mounts, "0::/\n", {"cg/cpu.max": "200000 100000"})
    assert (tmp_path / "mountinfo").stat().st_size > 1 << 19
    tracemalloc.start()
    try:
        assert cpu_limit(info, cg) == 2
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 << 10, peak
