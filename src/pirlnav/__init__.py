"""PIRLNav: imitation pretraining and RL finetuning for ObjectNav, on an embedded simulator."""

__version__ = "0.1.0"
