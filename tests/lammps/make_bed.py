#!/usr/bin/env python3
"""Generate a LAMMPS data file (atom_style sphere) for tests/lammps/bench_bed.in.

N spheres with diameters uniform in [dmin, dmax] sit on a loose simple-cubic lattice
(spacing = dmax * (1 + gap), so no two spheres overlap and none touches the floor z=0);
they settle under gravity once the deck runs.  Box: x fixed walls, y periodic, z floor at 0.

Atoms lines:  id type diameter density x y z      (LAMMPS atom_style sphere)
Optional Velocities lines: id vx vy vz wx wy wz   (only with --vmax > 0)

Standard library only (no numpy).  Deterministic for a given --seed.

Usage:  python3 make_bed.py N [-o bed.data] [--ny 10] [--nx 40] [--seed 1] ...
"""
import argparse
import math
import random
import sys


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("n", type=int, help="number of particles")
    p.add_argument("-o", "--output", default="bed.data")
    p.add_argument("--dmin", type=float, default=45e-6, help="min diameter [m]")
    p.add_argument("--dmax", type=float, default=75e-6, help="max diameter [m]")
    p.add_argument("--density", type=float, default=4430.0, help="[kg/m^3]")
    p.add_argument("--gap", type=float, default=0.05, help="lattice spacing = dmax*(1+gap)")
    p.add_argument("--nx", type=int, default=40, help="lattice sites along x (bed length)")
    p.add_argument("--ny", type=int, default=10, help="lattice sites along y (periodic width)")
    p.add_argument("--xmargin", type=float, default=4.0,
                   help="free space left of the bed (blade start) and right of it, in lattice spacings")
    p.add_argument("--zextra", type=float, default=1e-3, help="empty space above the bed [m]")
    p.add_argument("--jitter", type=float, default=0.3,
                   help="random lattice offset, fraction of the free gap (0..1), keeps no-overlap")
    p.add_argument("--vmax", type=float, default=0.0,
                   help="if >0: uniform random velocity components in [-vmax, vmax] m/s")
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args(argv)

    if a.n <= 0:
        p.error("N must be positive")
    if not (0 < a.dmin <= a.dmax):
        p.error("need 0 < dmin <= dmax")
    rng = random.Random(a.seed)

    s = a.dmax * (1.0 + a.gap)               # lattice spacing
    per_layer = a.nx * a.ny
    nz = int(math.ceil(a.n / per_layer))
    x0 = a.xmargin * s                       # left edge of the bed
    lx = (a.nx + 2.0 * a.xmargin) * s
    ly = a.ny * s                            # periodic: exactly ny spacings
    lz = nz * s + a.zextra

    atoms = []
    i = 0
    for k in range(nz):
        for jy in range(a.ny):
            for ix in range(a.nx):
                if i >= a.n:
                    break
                d = rng.uniform(a.dmin, a.dmax)
                free = 0.5 * (s - d)         # room to move without touching any neighbour site
                jit = a.jitter * free
                x = x0 + (ix + 0.5) * s + rng.uniform(-jit, jit)
                y = (jy + 0.5) * s + rng.uniform(-jit, jit)
                z = (k + 0.5) * s + rng.uniform(-jit, jit)
                i += 1
                atoms.append((i, d, x, y, z))

    lines = []
    lines.append("LAMMPS data file: %d spheres, d in [%g, %g] m, lattice %g m, seed %d (make_bed.py)"
                 % (a.n, a.dmin, a.dmax, s, a.seed))
    lines.append("")
    lines.append("%d atoms" % a.n)
    lines.append("1 atom types")
    lines.append("")
    lines.append("%.17g %.17g xlo xhi" % (0.0, lx))
    lines.append("%.17g %.17g ylo yhi" % (0.0, ly))
    lines.append("%.17g %.17g zlo zhi" % (0.0, lz))
    lines.append("")
    lines.append("Atoms # sphere")
    lines.append("")
    for (i, d, x, y, z) in atoms:
        lines.append("%d 1 %.17g %.17g %.17g %.17g %.17g" % (i, d, a.density, x, y, z))
    if a.vmax > 0.0:
        lines.append("")
        lines.append("Velocities")
        lines.append("")
        for (i, d, x, y, z) in atoms:
            v = [rng.uniform(-a.vmax, a.vmax) for _ in range(3)]
            lines.append("%d %.17g %.17g %.17g 0 0 0" % (i, v[0], v[1], v[2]))
    with open(a.output, "w") as f:
        f.write("\n".join(lines) + "\n")

    sys.stderr.write("wrote %s: N=%d, layers=%d, box %.6g x %.6g x %.6g m, bed x in [%.6g, %.6g]\n"
                     % (a.output, a.n, nz, lx, ly, lz, x0, x0 + a.nx * s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
