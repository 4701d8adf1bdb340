"""One router per resource; `server.app.create_app` includes each with one line.

Which store access a route uses:

- `SessionDep` (a sync route, an ORM session that `StoreRouter` commits as the route returns):
  the default, for every route not called on each answer of the label page.
- `in_plain` (an async route, plain SQL on one connection, in the event loop on SQLite): only
  the routes the label page calls on every answer (`GET /api/label/next`, `POST /api/label`),
  where an ORM session cost more than their statements; they call only functions taking a `db.Plain`.
- `in_store` (an async route, an ORM session in one threadpool call): an async route of the
  label page whose store work needs the ORM (`POST /api/label/undo`).

A route uses one of them, once. Raise `storage.errors.InputError` for bad input (422); any other
exception is a bug (500)."""
