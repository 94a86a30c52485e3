"""Planning a task with one method: a timing method and the inverse model, or the OCP of the
task's problem (``problems/``), nominal or robust."""
