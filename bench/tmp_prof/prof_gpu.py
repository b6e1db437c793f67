import cProfile, pstats, sys, time, torch
sys.path.insert(0, 'bench')
import tracking_gpu as tg
from pogs_bt.perception.scene_model import SceneModel
model = SceneModel.load('data/model_scan', 'cuda')
tg.run(model, 'gsplat', 6, 320, 8)  # warm up
pr = cProfile.Profile(); pr.enable()
r = tg.run(model, 'gsplat', 20, 320, 8)
pr.disable(); print(r)
p = pstats.Stats(pr); p.sort_stats('tottime').print_stats(25); p.print_callers('compile')
p.sort_stats('cumtime').print_stats(30)
from torch.profiler import profile, ProfilerActivity
with profile(activities=[ProfilerActivity.CPU, ProfilerActivity.CUDA]) as prof:
    tg.run(model, 'gsplat', 6, 320, 8)
print(prof.key_averages().table(sort_by="cuda_time_total", row_limit=25))
