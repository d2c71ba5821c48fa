"""contrack.contacts: hand-object contact targets (docs/contacts.md).

* :mod:`~contrack.contacts.mesh_query`: exact point-to-mesh distance; accelerated 5 mm contact query.
* :mod:`~contrack.contacts.segments`: MANO vertices -> 15 finger-segment contacts per object (part).
* :mod:`~contrack.contacts.link_groups`: 15 segments -> robot link groups (data per embodiment),
  and nearest-neighbour resampling to the 60 Hz action rate.
* :mod:`~contrack.contacts.stage`: the ``contrack contacts`` stage on a whole clip.
"""
