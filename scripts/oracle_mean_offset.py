"""Signed whole-crop z per channel of honest re-renders against a reference: a mean offset shared
by every trial (the reference's own error over the crop, or an image change since it was rendered)
shows as z of one sign in every channel; a wrong variance model shows as |z| spread beyond 1 and an
own-pass variance far from the reference-scaled one.

    python scripts/oracle_mean_offset.py damasse_metallic 16,0,96,96 32,32,4,4

Prints per render: spp, z per channel (robust candidate variance, as ``compare``), the same z with
the reference-scaled variance only, own/scaled variance ratio, and the relative mean difference.
"""
import sys

import numpy as np

import mitsuba_fabric as mf
from mitsuba_fabric.jobs.reference import catalog as C
from mitsuba_fabric.jobs.reference import regression as RG
from mitsuba_fabric.oracle.multiscale import candidate_variance

FIRST_SEED = 7000      # below the reference seeds, away from the validation study's


def main(name, crop_arg, spps_arg):
    mf.set_variant(mf.default_variant())
    entry = {x.name: x for x in C.load_catalog()}[name]
    x, y, w, h = (int(v) for v in crop_arg.split(","))
    layers, meta = C.read_reference(entry)
    r = np.asarray(layers["rgb"], np.float64)[y:y + h, x:x + w, :3]
    vr = np.asarray(layers["variance"], np.float64)[y:y + h, x:x + w, :3]
    cand = RG.Candidate(entry, (x, y, w, h))
    for i, spp in enumerate(int(v) for v in spps_arg.split(",")):
        res = cand.render(spp, FIRST_SEED + i, min(8, spp))
        c = res.rgb[..., :3].astype(np.float64)
        own = res.variance[..., :3]
        vc, _ = candidate_variance("robust", vr, meta.get("variance_dof"), reference_spp=meta["spp"],
                                   candidate_spp=spp, own_variance=own)
        scaled = vr * meta["spp"] / spp
        d = (c - r).sum((0, 1))
        print(f"spp {spp:4d} z {np.round(d / np.sqrt((vr + vc).sum((0, 1))), 2)} "
              f"z(reference-scaled variance) {np.round(d / np.sqrt((vr + scaled).sum((0, 1))), 2)} "
              f"own/scaled {np.round(own.sum((0, 1)) / scaled.sum((0, 1)), 2)} "
              f"mean diff % {np.round(100 * (c.sum((0, 1)) / r.sum((0, 1)) - 1), 2)}", flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 4:
        print(__doc__.strip().splitlines()[-3].strip(), file=sys.stderr)
        sys.exit(2)
    main(*sys.argv[1:])
