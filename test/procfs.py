"""Test helper: a process's children and files from /proc (Linux), for tests that
look at what vsa_arm_launch started."""

import os


def children(pid):
    """PIDs whose parent is pid (from /proc)."""
    out = []
    for entry in filter(str.isdigit, os.listdir('/proc')):
        try:
            with open(f'/proc/{entry}/stat') as f:
                if int(f.read().rsplit(')', 1)[1].split()[1]) == pid:
                    out.append(int(entry))
        except (OSError, IndexError, ValueError):
            pass
    return out


def proc_file(pid, name):
    """/proc/<pid>/<name> split at NULs (cmdline, environ)."""
    with open(f'/proc/{pid}/{name}', 'rb') as f:
        return [item.decode() for item in f.read().split(b'\0') if item]


def child_with_node(pid, node):
    """The PID of launcher ``pid``'s child process that runs ``node`` (its
    ``--node <node>=...`` argument)."""
    for child in children(pid):
        try:
            if any(a.startswith(f'{node}=') for a in proc_file(child, 'cmdline')):
                return child
        except OSError:
            continue
    raise AssertionError(f'no child of {pid} runs {node}')
