"""The tracker's settings (:class:`~pogs_bt.perception.tracking.tracker.Tracker`): each
default with the measurement behind it, where one was made."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TrackerConfig:
    iterations: int = 8
    lr_rot: float = 0.02  # rad per Adam step at the start of a frame
    lr_trans: float = 0.006  # m per Adam step
    lr_decay: float = 0.3  # lr at the last iteration, relative to the first
    feature_weight: float = 1.0
    depth_weight: float = 0.3  # stereo depth at a metre is off by a centimetre or two
    depth_scale: float = 0.01  # m: Geman-McClure scale; residuals well past it stop pulling
    width: int = 160  # tracking image width (the feature map's)
    max_gaussians: int = 600  # per object, the most opaque
    layer: int = 128  # torch rasteriser pass depth: few Gaussians piled deep in few tiles
    backend: str = "auto"  # auto: gsplat on CUDA when it imports, else the torch rasteriser
    # torch.compile the tensor math around the rasteriser (CUDA only; opt-in). Measured on
    # an H100 (2026-12-17, 8 iterations): "default" 0.91x the eager step (the launches it
    # saves are few once the pose math is on the host and the loss' gradient written out,
    # and its guards cost host time); "reduce-overhead" (CUDA graphs) fails: the assessment
    # reads a composite a later replay has overwritten
    compile: bool = False
    compile_mode: str = "default"
    # on CUDA, the loss and its gradient as two Triton kernels (render_loss_fused) where
    # Triton imports (it ships with CUDA builds of torch), instead of ~20 ops each way
    fused_loss: bool = True
    extrapolate: float = 1.0  # fraction of the last frame's motion to continue
    # a frame after an object not held was seen moving (moved rest_motion or more, and
    # fitted catch_up_gain better than at its last pose) gets this many more iterations
    # (0: never): a carried object outruns 8 (see Tracker._catch_up)
    catch_up_iterations: int = 8
    catch_up_gain: float = 0.05
    # an object not held keeps its last pose where the frame's fit explains it worse by
    # more than this (confidence): what is not pushed does not move, and the optimiser's
    # steps on a still object are noise that adds up (see :meth:`Tracker._hold_still`)
    hold_still: bool = True
    hold_margin: float = 0.0
    depth_tolerance: float = 0.02  # m: a pixel's depth agrees within this
    confident: float = 0.4  # confidence at or above: tracking
    lost_below: float = 0.3  # confidence below this ...
    lost_after: int = 3  # ... for this many frames in a row: lost
    min_visible: float = 0.15  # less of the object in view: uncertain, pose held
    relocalize_yaws: int = 12
    relocalize_candidates: int = 6
    relocalize_refine: int = 6  # hypotheses refined (distinct places or yaws)
    # each hypothesis' cheap score is the best over xy shifts up to this far (m), in this
    # step: a cluster's centre is not the object's (a 27 cm shoe half claimed by its old
    # estimate), and unshifted the score put the shoe's true yaw 5 cm off below 40 others
    # (refined it reached 0.70, the shoe rack's slats 0.57)
    relocalize_shift: float = 0.06
    relocalize_shift_step: float = 0.02
    relocalize_iterations: int = 20
    accept_relocalized: float = 0.35  # at least this, and ...
    accept_of_reference: float = 0.6  # ... this fraction of the object's reference confidence
    relocalize_margin: float = 0.1  # a search replaces a pose still held only when this much better
    # in a contest, the margin shrinks by this times the hypothesis' feature gain over the
    # defended estimate's (see ObjectSearch._contest_margin)
    contest_feature_weight: float = 0.5
    relocalize_tie: float = 0.02  # search results ranked this close: the better features win
    defend_refine: int = 3  # turns of a contested estimate refined in its defence
    # an estimate under this fraction of its reference claims no pixels from other
    # objects' searches, and a hypothesis near it contests it (see ObjectSearch.claims)
    claim_of_reference: float = 0.8
    # an object refuted by touch or a wrist look in the last refuted_for_s is searched for
    # on every point, claimed or not (see ObjectSearch.candidates)
    search_claimed_when_refuted: bool = True
    # search results are ranked by confidence less this much per metre from the object's
    # last estimate: most objects stay where they were, and two of similar size fill each
    # other's depth alike (measured: the jigsaw's model on the iron's place 0.74, on its
    # own 0.71; an iron and jigsaw swapped places that way and the iron's grasp took the
    # jigsaw)
    relocalize_distance_cost: float = 0.4
    reference_full: float = 0.6  # a reference confidence at or above this: thresholds as set
    reference_floor: float = 0.5  # thresholds scale down with the reference to this fraction
    # a held object whose fit falls below this fraction of its reference may have turned in
    # the fingers: turns about the grip axis by these angles (both ways) are tried
    turn_search_below: float = 0.85
    turn_search_deg: tuple[float, ...] = (10.0, 20.0, 30.0, 45.0)
    turn_refine: int = 2  # best-scoring turns refined
    turn_margin: float = 0.05  # a turn replaces the followed pose when this much more confident
    # the same search about world up for an object not held (a person turning it on the
    # table faster than the optimiser's step follows)
    yaw_search: bool = True
    chronic_below: float = 0.7  # a fit under this fraction of the reference for a while ...
    chronic_every: int = 5  # ... is searched every this many frames ...
    chronic_deg: tuple[float, ...] = (90.0, 135.0, 180.0)  # ... over these turns too
    upright_deg: float = 15.0  # ... for an object standing within this of its scanned tilt
    # an object at rest (moved less than rest_motion, m, in a frame) and tilted less than
    # upright_snap_deg from its scan stands as scanned (see Tracker._settled)
    keep_upright: bool = True
    upright_snap_deg: float = 25.0
    rest_motion: float = 0.01
    # a place refuted by touch (a grasp there closed on nothing) is not searched again
    # within this radius (m) for this long (s of tracker time)
    refuted_radius: float = 0.06
    refuted_for_s: float = 60.0
    refuted_yaw_deg: float = 8.0  # a refuted pose: also within this yaw (Refutations.refutes)
    # a searched-for object rests on something: its bottom within this of the table or of
    # the top of another tracked object under it (m)
    support_tolerance: float = 0.03
    # two estimates in one place are one too many unless one stands this much higher (m):
    # then it is on or inside the other (a shoe in its rack; see ObjectRelations.overlap)
    inside_step: float = 0.006
    rest_radius: float = 0.05  # m: an object put on another rests there until either moves this far
    # a close look (refine) also tries each object turned half round, taken where this
    # much more confident (see CloseLook.half_turn_check)
    refine_half_turn: bool = True
    # a close look refines an object standing within upright_snap_deg of its scanned stance
    # as standing: levelled first, turned about up alone (see CloseLook.run)
    refine_standing: bool = True
    half_turn_margin: float = 0.03
    half_turn_iterations: int = 40  # the turned candidate's refinement (it starts further off)
    half_turn_feature_slack: float = 0.015  # its feature gain: at least the estimate's less this
    half_turn_level_tilted: bool = True  # a tilted estimate: stood up first (else left alone)
    half_turn_max_dz: float = 0.02  # m: a half turn about up stands as high as the estimate
    half_turn_shift: bool = True  # the turned candidate starts at the cheap score's best shift
    # appearance as evidence (see Tracker.unlike): where an object's features at the start
    # explained its pixels at least this well (feature gain) ...
    feature_evidence_min: float = 0.3
    # ... a pose whose features explain them under this fraction of that is not the object
    features_of_reference: float = 0.25
    seed: int = 0
