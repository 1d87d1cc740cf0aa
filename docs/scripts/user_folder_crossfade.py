"""What a scene fit could reach on the user-style folder if every blend of codes rendered the
cross-fade of its training images (issue 20; docs/experiments.md, "Blends trained to
cross-fade"). A numpy/scipy replica of crates/experiments/src/nfmp/user_folder.rs (scenes,
trajectories) and of nfmp's mean joint error; it checks itself against the Rust code through
the retrieval error it prints (19.09° in the reproduction's reports).

For each unseen 4x4 scene: the convex weights of the nine training images whose blend is
closest to the scene (non-negative least squares with a heavily weighted sum-to-one row),
after an optional Gaussian blur of every image; the training trajectories blended with those
weights; and, for comparison, retrieval by the sharp full-image loss and the bilinear weights
of the true disc position.

Run: python3 -m venv v && v/bin/pip install numpy scipy && v/bin/python docs/scripts/user_folder_crossfade.py
"""
import numpy as np
from scipy.optimize import nnls
from scipy.ndimage import gaussian_filter
S=64
def scene(p):
    cx,cy,r=16+32*p[0],14+28*p[1],7.0
    sub=(np.arange(4)+0.5)/4
    ys=(np.arange(S)[:,None]+sub[None,:]).reshape(-1); xs=ys.copy()
    Y,X=np.meshgrid(ys,xs,indexing='ij')
    img=np.tile(np.array([0.8,0.78,0.7]),(S*4,S*4,1))
    bar=((Y>=52)&(Y<58)&(X>=8)&(X<56)); img[bar]=[0.35,0.35,0.40]
    d=((X-cx)**2+(Y-cy)**2)<=r*r; img[d]=[0.85,0.2,0.15]
    img=img.reshape(S,4,S,4,3).mean((1,3))
    return np.round(img*255)/255
def mj(t): return t**3*(10-15*t+6*t*t)
def traj(p):
    a,b=2*p[0]-1,2*p[1]-1; t=np.linspace(0,1,100); s=mj(t); h=np.sin(np.pi*t)
    g1=0.6*np.sin(1.5*a+0.5*b); g2=0.5*a*np.cos(1.2*b); g3=0.4*(a*a-b*b); g4=0.5*np.sin(np.pi*a*b/1.5+a)
    j=np.arange(7)
    return 0.3*(j-3)[None,:]+s[:,None]*(g1*np.cos(j)+g2*np.sin(1.3*j+0.4)+g3*np.cos(0.7*j+1.1))[None,:]+h[:,None]*(g4*np.sin(0.9*j+2.0))[None,:]
def err(a,b): return np.degrees(np.sqrt(((a-b)**2).sum(1)).mean())
def grid(n):
    f=lambda i: 0.5 if n==1 else i/(n-1)
    return [(f(i),f(k)) for i in range(n) for k in range(n)]
tr=grid(3); te=grid(4)
TI=[scene(p) for p in tr]; TQ=[traj(p) for p in tr]
res={}
for name,sig in [('sharp',0),('blur2',2),('blur4',4),('blur8',8)]:
    f=(lambda im: gaussian_filter(im,(sig,sig,0))) if sig else (lambda im: im)
    A=np.stack([f(i).ravel() for i in TI],1)
    A1=np.vstack([A,1e3*np.ones((1,9))])
    es=[];er=[]
    for p in te:
        b=f(scene(p)).ravel(); w,_=nnls(A1,np.concatenate([b,[1e3]]))
        q=sum(wi*qi for wi,qi in zip(w,TQ)); es.append(err(q,traj(p)))
        k=np.argmin(((A-b[:,None])**2).sum(0)); er.append(err(TQ[k],traj(p)))
    print(name,'xfade-nnls demos blend %.2f  retrieval(img) %.2f'%(np.mean(es),np.mean(er)))
# bilinear barycentric
es=[]
for p in te:
    w=np.zeros(9)
    for i,(u,v) in enumerate(tr):
        w[i]=max(0,1-abs(u-p[0])/0.5)*max(0,1-abs(v-p[1])/0.5)
    q=sum(wi*qi for wi,qi in zip(w,TQ)); es.append(err(q,traj(p)))
print('bilinear demos blend %.2f'%np.mean(es))
