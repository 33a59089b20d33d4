"""Pages people open: the self-contained 3-D view of workspaces and plans (scene data in
:mod:`srlplan.view.scene`, the page and its renderer in :mod:`srlplan.view.page`)."""
