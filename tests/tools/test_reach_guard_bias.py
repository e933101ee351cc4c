"""Whatever the localiser says, the arm does not touch the placer: a reach driven by a localiser that
is wrong by centimetres toward the placer's gripper ends without a contact, retreat included."""

from __future__ import annotations

import numpy as np

from tools import reach_demo


class Biased:
    """A localiser that is off by a fixed offset (root frame, m)."""

    def __init__(self, inner, offset_m) -> None:
        self.inner = inner
        self.offset = np.asarray(offset_m, dtype=float)

    def predict(self, features):
        return self.inner.predict(features) + self.offset


def test_a_badly_wrong_localiser_never_makes_the_arm_touch_the_placer():
    from calibrationless.geometry import oracle_localiser

    seed = 0
    session = reach_demo.ReachSession(reach_demo.resolve_profile("sim"), seed, vision_period_s=0.2)
    true_reach = None
    try:
        true_reach = reach_demo.TrueReach(session.instance, session.base, session.config)
        clearance = reach_demo.PlacerClearance(session.wc.root_T_placer_base, {**session.base, **session.ready_deg})
        rng = np.random.default_rng(7)
        (p, _), = reach_demo.random_placements(1, rng, true_reach, session.wc.root_T_placer_base, reachable=True,
                                              placer_ok=clearance)
        # 3 cm beyond the block (toward the placer and its gripper), then 2.5 cm low
        for k, offset in enumerate(((-0.03, 0.0, 0.0), (0.0, 0.0, -0.025))):
            loc = Biased(oracle_localiser(session.instance), offset)
            rec = session.trial(k, p, "biased", loc, place=k == 0)
            assert rec.true_contacts == 0, rec.contact_links
            assert rec.retreat_ok is True
        assert session.teleports == 0
    finally:
        if true_reach is not None:
            true_reach.close()
        session.close()
