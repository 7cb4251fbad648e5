"""Navigation planners: SceneDiffuser trajectory diffusion on 2-D paths, and the BC baseline."""
