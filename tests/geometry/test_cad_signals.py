"""Reading a CAD mould leaves the process's signal handling as it was.

gmsh's library sets SIGINT, SIGTERM and SIGPIPE to their defaults when it initialises, behind
Python's back: afterwards a SIGTERM killed the runtime without its shutdown, and a write to a
closed pipe (a worker process that had ended) killed the whole process with exit 141.
"""

from __future__ import annotations

import subprocess
import sys

CHILD = r"""
import os, signal
from drapecell.core.geometry.corpus import gmsh_session

seen = []
signal.signal(signal.SIGTERM, lambda number, frame: seen.append("term"))
with gmsh_session() as gmsh:
    gmsh.model.occ.addBox(0, 0, 0, 1, 1, 1)
    gmsh.model.occ.synchronize()
    os.kill(os.getpid(), signal.SIGTERM)  # while the kernel is open
os.kill(os.getpid(), signal.SIGTERM)  # and after it is closed
try:
    os.kill(os.getpid(), signal.SIGINT)  # Python's own handler: KeyboardInterrupt
except KeyboardInterrupt:
    seen.append("int")
read_end, write_end = os.pipe()
os.close(read_end)
try:
    os.write(write_end, b"x")
except BrokenPipeError:
    seen.append("pipe")
print(",".join(seen))
"""


def test_a_cad_session_leaves_sigterm_sigint_and_sigpipe_to_the_process():
    done = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert done.stdout.strip() == "term,term,int,pipe", done.stdout
