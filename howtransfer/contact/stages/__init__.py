"""One module per contact stage, each a pure ``run(<Stage>Inputs, config) -> <Stage>Result``
(typed frozen inputs, frames and units in the field names). The task of the same name in
``tasks/`` loads the inputs once, calls ``run`` and converts the result to its artifact."""
