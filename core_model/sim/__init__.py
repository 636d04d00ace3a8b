"""The simulated world: the one room of the project that imports PyBullet.

* :mod:`.world` the brick world (physics, TinyRenderer rendering of RGB and instance masks);
* :mod:`.visibility` what each camera sees of each brick (silhouettes, visible fractions);
* :mod:`.connections` LEGO stud connections (fixed constraints for seated bricks);
* :mod:`.render` masks + depth of placed bricks (the annotation tool's render-and-compare);
* :mod:`.player` the step player, which decides what "stands" means for the generators, playback and
  everything built on them;
* :mod:`.playback` headless playback of scenes and datasets, and its report;
* :mod:`.stepping` going back and forth between saved steps (the player and the robot cell share it);
* :mod:`.gl` the renderer's conventions without PyBullet (OpenCV cameras as OpenGL matrices, light, ground);
* :mod:`.synthesis` inference by synthesis: a light renderer of the library, the camera-proof score and
  the search that turns the network's prediction into one that agrees with every view and stands;
* :mod:`.robot` the Franka Panda cell that builds a model from instructions, step by step, and judges it;
  :mod:`.robot_bench` times it (``bench assemble``).

Nothing outside ``core_model/sim`` imports pybullet; the rest of ``core_model`` never imports this package
at module level, so ``core_model.network`` imports without PyBullet installed.
"""
