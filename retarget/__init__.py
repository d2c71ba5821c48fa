"""contrack.retarget"""
