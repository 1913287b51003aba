import numpy as np, time, sys
from rheompm.render.preview import render_particles
def cube(center, size, n):
    g=(np.arange(n)+0.5)/n-0.5
    p=np.stack(np.meshgrid(g,g,g,indexing='ij'),-1).reshape(-1,3)*size+center
    return p
N=int(sys.argv[1]) if len(sys.argv)>1 else 40
a=cube(np.array([0.28,0.2,0.5]),0.25,N); b=cube(np.array([0.72,0.45,0.5]),0.25,N)
# squash a into a puddle
a[:,1]=(a[:,1]-0.075)*0.35+0.02; a[:,0]=(a[:,0]-0.28)*1.6+0.28; a[:,2]=(a[:,2]-0.5)*1.6+0.5
p=np.concatenate([a,b]); speed=np.concatenate([np.linalg.norm(a-[0.28,0,0.5],axis=1)*3, np.full(len(b),2.0)+ (b[:,1]-0.45)])
t=time.perf_counter()
render_particles(sys.argv[2], p, speed, [0,0,0],[1,1,1], title="two cubes  t = 0.40 s", label="speed [m/s]")
print(len(p), time.perf_counter()-t)
