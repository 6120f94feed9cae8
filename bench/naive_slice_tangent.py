"""Measure the false occlusion of the nominal-slice tangent on planes (docs/algorithm.md, "Snapping").

The seed compares every sample with the tangent t(theta) of the *nominal* slice
direction. A snapped sample (and, under perspective, any sample off the image
centre) does not lie in that slice, so on a plane it can rise above t(theta).
This script evaluates that variant with the slow loop (hbao_ref.reference) and prints the
false occlusion it creates on tilted planes next to hbao-ref's per-sample
tangent. Run: python bench/naive_slice_tangent.py
"""
import math, sys, numpy as np
import os
sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', 'tests'))
from hbao_ref.reference import estimator as rl
from scenes import plane_depth, tilted_normal
from hbao_ref import Camera, HBAOParams, hbao
cam = Camera.perspective(60.0, 64, 48)
orig = rl.sample_term
def naive_factory():
    state = {}
    def term(P, n, V, S, R, bias, mode="angle"):
        D = rl._sub(S, P); d2 = rl._dot(D, D)
        if d2 == 0: return None
        r = math.sqrt(d2)/R
        if not r < 1: return None
        sin_phi = D[2]/math.sqrt(d2)
        vx, vy = state['dir']
        tz = -(n[0]*vx + n[1]*vy)/n[2]
        t = math.atan2(tz, 1.0)
        return sin_phi - math.sin(min(t+bias, math.pi/2)), r
    return term, state
term, state = naive_factory()
# patch: hbao_pixel computes dx,dy; wrap math.cos to capture? simpler: re-implement direction capture
src = open(rl.__file__).read().replace("dx, dy = math.cos(theta), -math.sin(theta)", "dx, dy = math.cos(theta), -math.sin(theta); STATE['dir'] = (dx, -dy)").replace("term = sample_term(", "term = NAIVE(")
ns = {'__package__': 'hbao_ref.reference'}; exec(compile(src, 'naive', 'exec'), ns); ns['STATE'] = state; ns['NAIVE'] = term
for tilt in [0, 30, 60, 80, 85]:
    n = tilted_normal(tilt, 37.0)
    d = plane_depth(cam, n, [0,0,-5.0]); d[~(d>0)] = np.inf
    p = HBAOParams(radius=1.0, angle_bias_deg=0.0, directions=8, steps=8)
    nm = np.broadcast_to(n, d.shape+(3,))
    naive = ns['hbao_loop'](d, cam, p, normals=nm, noise=ns['np'].asarray(__import__('hbao_ref').noise_texture(size=4, seed=0)))
    ours = hbao(d, cam, p, normals=nm)
    fin = np.isfinite(d)
    print(f"tilt {tilt:2d}: nominal-slice tangent max false occlusion {1-naive[fin].min():.4f} mean {1-naive[fin].mean():.5f}; per-sample tangent max {1-ours[fin].min():.2e}")
