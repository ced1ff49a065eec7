"""Perception from RGB-D (paper IV): camera noise, synthetic data, segmentation and pose, ICP refinement."""
