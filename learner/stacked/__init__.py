"""K independent delayed-SAC learners stacked along a member axis (``scenaug train --seeds K``), with their replay."""
