"""The reference for ``policy=dagger``'s mixed SR (section 20): the same draws (``beta``, seeded by
the episode id) with a learner that always gives one fixed answer, e.g. TURN_LEFT ("000, 500"),
a learner that knows nothing but rarely does harm. A mixed SR above this one is the learner's own
contribution.

    OMP_NUM_THREADS=1 PYTHONPATH=. python -m g2p.evaluate policy=dagger \\
        policy.target=scripts.research.constant_mix.ConstantMixture +policy.params.answer="'000, 500'" \\
        scale=cpu paradigm=pixel split=val_unseen out=...
"""
from g2p.policies import DaggerMixture


class ConstantLearner:
    def __init__(self, text: str) -> None:
        self.text = text

    def reset(self, episode, sim) -> None:
        pass

    def fork(self) -> "ConstantLearner":
        return self


class ConstantMixture(DaggerMixture):
    name = "dagger"  # the same seed stream as policy=dagger

    @classmethod
    def from_config(cls, cfg, beta: float, answer: str = "000, 500", **_) -> "ConstantMixture":
        cls._check_own(beta)
        return cls(cfg.paradigm.name, ConstantLearner(answer), beta)

    @classmethod
    def check(cls, beta=None, **_) -> None:
        cls._check_own(beta)

    @classmethod
    def identity(cls, **_) -> dict:
        return {}

    @staticmethod
    def answer_all(policies, views):
        oracle = [p.rng.random() < p.beta for p in policies]  # drawn as DaggerMixture draws them
        return [p.gt.answer(v) if o else p.learned.text for p, v, o in zip(policies, views, oracle)]
