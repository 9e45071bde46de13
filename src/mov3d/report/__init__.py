"""The HTML report of ``mov3d reconstruct`` (and its offline mesh viewer, ``viewer.js``)."""
