#!/usr/bin/env python3
"""BROAD trial 21: how far the gyro alone disagrees with the optical truth, per
rate decile, over 0.5 s windows (integrated gyro rotation vs the truth's
relative rotation). A rate-proportional disagreement is scale or axis
misalignment, which no bias estimate removes. Reads ../shared/data.

    python3 tests/broad_gyro_vs_truth.py
"""
import csv
import math
import pathlib
import sys

data = pathlib.Path(__file__).resolve().parent.parent.parent / "shared" / "data"
if not data.is_dir():
    sys.exit("SKIPPED: ../shared/data is absent")
def mul(a,b):
    return (a[0]*b[0]-a[1]*b[1]-a[2]*b[2]-a[3]*b[3], a[0]*b[1]+a[1]*b[0]+a[2]*b[3]-a[3]*b[2], a[0]*b[2]-a[1]*b[3]+a[2]*b[0]+a[3]*b[1], a[0]*b[3]+a[1]*b[2]-a[2]*b[1]+a[3]*b[0])
def conj(q): return (q[0],-q[1],-q[2],-q[3])
def rv(v):
    a=math.sqrt(sum(x*x for x in v))
    if a<1e-12: return (1.0,0.5*v[0],0.5*v[1],0.5*v[2])
    s=math.sin(a/2)/a; return (math.cos(a/2),v[0]*s,v[1]*s,v[2]*s)
def angle(q):
    w=min(1.0,abs(q[0])); return 2*math.acos(w)
rows=list(csv.reader(open(data / 'imu-broad' / '21_undisturbed_fast_combined.csv')))[1:]
t=[float(r[0]) for r in rows]; g=[tuple(float(x) for x in r[1:4]) for r in rows]; gt=[tuple(float(x) for x in r[7:11]) for r in rows]
W=143  # 0.5 s
res=[]
for s0 in range(3000, len(rows)-W, W):
    if any(math.isnan(gt[i][0]) for i in (s0, s0+W)): continue
    q=(1.0,0,0,0); rate=0
    for i in range(s0+1, s0+W+1):
        dt=t[i]-t[i-1]; q=mul(q, rv([x*dt for x in g[i]])); rate+=math.sqrt(sum(x*x for x in g[i]))
    truth=mul(conj(gt[s0]), gt[s0+W])  # sensor-frame relative rotation
    err=mul(conj(truth), q)
    res.append((rate/W, angle(err)/(t[s0+W]-t[s0]), angle(truth)))
res.sort()
n=len(res)
for k in range(0,n,max(1,n//10)):
    chunk=res[k:k+n//10]
    if chunk: print("mean rate %.2f rad/s: gyro vs truth rate error %.4f rad/s (rotation %.2f rad per 0.5 s)"%(sum(c[0] for c in chunk)/len(chunk), sum(c[1] for c in chunk)/len(chunk), sum(c[2] for c in chunk)/len(chunk)))
