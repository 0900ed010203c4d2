"""gaussgrasp: grasp unmodelled objects from a depth view, with objects as Gaussians.

An implementation of Maldonado, Klank and Beetz, *Robotic grasping of unmodeled objects using
time-of-flight range data and finger torque information* (IROS 2010), in JAX.

    import gaussgrasp as gg
    scene = gg.Scene.create(target_mean, target_cov, obstacle_means, obstacle_covs, table_z=0.0)
    grasp = gg.plan(scene)

    perception = gg.perceive(gg.load_cloud("scene.pcd"))   # plane, clusters, Gaussians
    grasp = gg.plan(perception.scene(target_index=0))       # in the table frame
"""

from .cost import CostParams as CostParams
from .cost import CostTerms as CostTerms
from .cost import candidate_cost as candidate_cost
from .frames import FramePerception as FramePerception
from .frames import perceive_frames as perceive_frames
from .io import CloudError as CloudError
from .io import load_cloud as load_cloud
from .perception import Perception as Perception
from .perception import perceive as perceive
from .plan import grasp_cost as grasp_cost
from .plan import plan as plan
from .plan import plan_batch as plan_batch
from .plan import sweep as sweep
from .types import MIN_STD as MIN_STD
from .types import Gaussian as Gaussian
from .types import Grasp as Grasp
from .types import HandModel as HandModel
from .types import Scene as Scene

__version__ = "0.1.0"
