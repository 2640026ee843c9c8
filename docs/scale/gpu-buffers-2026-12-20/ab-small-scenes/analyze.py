import json, glob, math, os, re, statistics as st
HERE = os.path.dirname(os.path.abspath(__file__))
rows = {}
for f in sorted(glob.glob(os.path.join(HERE, '*-*.json'))):
    b, r = re.match(r'.*/(old|new)-(\d+)\.json', f).groups()
    d = json.load(open(f))
    for x in d['rows']:
        k = (x['scene'], '8c' if x['compressed'] else str(x['width']), x['rays'])
        rows.setdefault(k, {}).setdefault(int(r), {})[b] = x['gpu_ms_median']
print("| scene | width | rays | old ms (median over runs) | new ms | new/old: geometric mean of the paired ratios [95 % t-interval] | pairs |")
print("|---|---|---|---|---|---|---|")
allr = []
for k, byr in sorted(rows.items()):
    pairs = [(v['old'], v['new']) for v in byr.values() if 'old' in v and 'new' in v]
    lr = [math.log(n / o) for o, n in pairs]
    allr += lr
    m = st.mean(lr); s = st.stdev(lr) / math.sqrt(len(lr))
    t = {2:12.71,3:4.30,4:3.18,5:2.78,6:2.57,7:2.45,8:2.36,9:2.31,10:2.26,11:2.23,12:2.20}.get(len(lr), 2.0)
    print(f"| {k[0]} | {k[1]} | {k[2]} | {st.median(o for o,_ in pairs):.2f} | {st.median(n for _,n in pairs):.2f} | {100*(math.exp(m)-1):+.2f} % [{100*(math.exp(m-t*s)-1):+.2f}, {100*(math.exp(m+t*s)-1):+.2f}] | {len(lr)} |")
m = st.mean(allr); s = st.stdev(allr)/math.sqrt(len(allr))
print(f"all rows pooled: {100*(math.exp(m)-1):+.2f} % [{100*(math.exp(m-1.98*s)-1):+.2f}, {100*(math.exp(m+1.98*s)-1):+.2f}] over {len(allr)} paired ratios")
