"""File formats: BVH, glTF/GLB and USD writers and readers (never imports torch)."""
