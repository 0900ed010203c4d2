"""Sec. VI grasp execution as one jitted program over a batch of worlds.

One world's episode, in phases (:class:`Phase`), all in one ``lax.while_loop`` of re-plan slots:

1. **Plan** (:mod:`.replan`): ``gaussgrasp.plan.plan_seeds`` on the world's believed scene, then
   the best candidate whose grasp and pre-grasp poses damped least squares IK reaches.
2. **Transit** (:mod:`.transit`, ``VIA`` then ``PRE``): to the pre-grasp pose
   ``ApproachParams.pre_distance`` behind the grasp, under the vector field (point attractor,
   table plane and obstacle spheres as repellers) and DLS IK at 240 Hz, over the obstacles near
   the way (``TransitParams.clearance``); a stalled transit goes on in joint space.
3. **Approach** (``APPROACH``): a straight line at ``ApproachParams.speed``; its goal waits for a
   palm held back, and the servo targets stay near the joints.
4. **Sense** (:mod:`.contact`): the six finger joint torques, with noise, low-pass filtered; a
   finger above ``SensingParams.torque_threshold`` while the hand moves in felt a contact, which
   is a collision unless :func:`.contact.classify` excuses it (the believed target's, the
   table's).
5. **Retreat and re-plan** (``RETREAT``, ``WAIT``; Eq. 13): with ``EpisodeParams.retry``, back
   off, add the fingertip as an obstacle Gaussian, re-plan at the next slot, approach again, at
   most ``EpisodeConfig.max_attempts`` times. Without retries the approach goes on blind.
6. **Pinch, lift, hold** (``READY``; :class:`Stage` ``HOLDING``): the 3-finger pinch (each joint
   with at most ``GripParams.torque``), lift ``GripParams.lift_height``, hold
   ``EpisodeConfig.hold_time``. Success: the object is still lifted at the end.
7. **Transport** (``CARRY``, ``RELEASE``; :mod:`.carry`), with ``EpisodeConfig.transport_time``:
   carry the object to ``TransportParams.drop_position`` past the perceived obstacles, lower it,
   open the hand and withdraw.

Every stage runs through the one step (:mod:`.step`: schedule, command, physics, sense,
transition, account), so the program holds one copy of the physics step.
"""

from .contact import classify as classify
from .contact import normal_forces as normal_forces
from .executor import Executor as Executor
from .outcome import Outcome as Outcome
from .params import BETA_RANGE as BETA_RANGE
from .params import ApproachParams as ApproachParams
from .params import ContactRules as ContactRules
from .params import EpisodeConfig as EpisodeConfig
from .params import EpisodeParams as EpisodeParams
from .params import GripParams as GripParams
from .params import SensingParams as SensingParams
from .params import TransitParams as TransitParams
from .params import TransportParams as TransportParams
from .state import PHASE_NAMES as PHASE_NAMES
from .state import EpisodeState as EpisodeState
from .state import Phase as Phase
from .state import Stage as Stage
