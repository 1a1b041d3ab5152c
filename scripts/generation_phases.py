#!/usr/bin/env python3
"""Per-generation phases of a farm run and worker utilisation from the store.

Usage: RUST_LOG=coordinator=debug flapfarm run CFG.toml --workers 2 --db A.db > /dev/null 2> run.log
       python3 scripts/generation_phases.py run.log A.db

Reads the coordinator's "generation done" debug lines (begin, enqueue, evaluate, end ms)
and the evaluations' wall_time_ms (simulated ones: worker_id set); utilisation =
sum of simulation time / (2 workers x sum of the generations' phases)."""
import re,sqlite3,sys,statistics as st
log=open(sys.argv[1]).read()
db=sqlite3.connect(sys.argv[2])
rows={}
for m in re.finditer(r"generation=(\d+) begin_ms=([\d.e-]+) enqueue_ms=([\d.e-]+) evaluate_ms=([\d.e-]+) end_ms=([\d.e-]+)",re.sub(r"\x1b\[[0-9;]*m","",log)):
    g=int(m.group(1)); rows[g]=list(map(float,m.groups()[1:]))
tot=[0,0,0,0,0]
for g,(b,e,ev,en) in sorted(rows.items()):
    busy,n=db.execute("select coalesce(sum(wall_time_ms),0),count(*) from evaluations where generation=? and worker_id is not null",(g,)).fetchone()
    tot=[tot[0]+b,tot[1]+e,tot[2]+ev,tot[3]+en,tot[4]+busy]
    if g<3 or g%10==0: print(g,n,"begin %.1f enq %.1f eval %.1f end %.1f busy/2 %.1f  evalloss %.1f"%(b,e,ev,en,busy/2,ev-busy/2))
b,e,ev,en,busy=tot
wall=b+e+ev+en
if busy == 0:
    sys.exit("no simulated evaluations with a worker_id in the store (an --in-process run?): nothing to measure")
print("sum: begin %.0f enq %.0f eval %.0f end %.0f | busy/2 %.0f | util within gens %.1f%%, util eval phase %.1f%%"%(b,e,ev,en,busy/2,100*busy/2/wall,100*busy/2/ev))
