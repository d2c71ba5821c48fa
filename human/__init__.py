"""contrack.human"""
