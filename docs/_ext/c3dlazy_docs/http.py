"""``c3dlazy-http-routes``: the service's routes, from the app itself.

The list of routes is ``c3dlazy.server.create_app().routes`` (Starlette's route table), so a
route added to the app is documented by the next build. Each route's text is the OpenAPI
operation the app serves (``GET /openapi.json``, when it has that route) or, failing that,
the one Starlette's :class:`~starlette.schemas.SchemaGenerator` reads from the endpoint's
docstring (YAML) — else the docstring as it is. A route with neither is a build warning
when ``c3dlazy_http_require_descriptions`` (conf.py) is true, else a note on the page;
with the OpenAPI document, "a description" is the operation's ``description`` (the
endpoint's docstring), not its one-line summary.

The app documented is the whole one (:func:`full_app`): a store in a temporary directory
and a tokens file, so the store's routes and their 401/403 answers are on the page.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .rst import GeneratedDirective, list_table, literal

OPENAPI_PATHS = ("/openapi.json", "/v1/openapi.json")


@contextlib.contextmanager
def full_app() -> Iterator[Any]:
    """``create_app()`` with every route: a store (in a temporary directory, removed after)
    and bearer tokens in force."""
    from c3dlazy.server import ServerConfig, create_app
    from c3dlazy.server.config import StoreSettings

    with tempfile.TemporaryDirectory(prefix="c3dlazy-docs-store-") as tmp:
        tokens = Path(tmp) / "tokens"
        tokens.write_text("docs-build-token admin\n", encoding="utf-8")
        settings = StoreSettings(root=str(Path(tmp) / "store"), tokens=str(tokens))
        app = create_app(ServerConfig(store=settings), access_log=lambda entry: None,
                         watch_loop=False)
        try:
            yield app
        finally:
            app.state.service.store.close()


def routes(app: Any) -> list[tuple[str, str, Any]]:
    """``(method, path, endpoint)`` of every HTTP route of ``app`` (HEAD left out)."""
    from starlette.routing import Mount, Route

    out: list[tuple[str, str, Any]] = []

    def walk(items: Any, prefix: str) -> None:
        for r in items:
            if isinstance(r, Mount):
                walk(r.routes, prefix + r.path)
            elif isinstance(r, Route):
                out.extend((method, prefix + r.path, r.endpoint)
                           for method in sorted((r.methods or {"GET"}) - {"HEAD"}))
    walk(app.routes, "")
    return out


def openapi(app: Any, table: list[tuple[str, str, Any]]) -> dict[str, Any]:
    """The app's own OpenAPI document if it serves one, else the one its docstrings give."""
    served = [p for m, p, _ in table if m == "GET" and p in OPENAPI_PATHS]
    if served:
        import anyio
        import httpx

        async def fetch() -> dict[str, Any]:
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://docs") as c:
                answer = await c.get(served[0])
                answer.raise_for_status()
                return dict(answer.json())
        return anyio.run(fetch)
    from starlette.schemas import SchemaGenerator

    gen = SchemaGenerator({"openapi": "3.0.0", "info": {"title": "c3dlazy", "version": "0"}})
    try:
        return dict(gen.get_schema(app.routes))
    except Exception:                      # a docstring that is not YAML: use the text
        return {"paths": {}}


def _schema_text(schema: dict[str, Any] | None) -> str:
    """A schema as a short reST phrase: a link-like name for ``$ref``, else its JSON."""
    if not schema:
        return ""
    if "$ref" in schema:
        name = str(schema["$ref"]).rsplit("/", 1)[-1]
        return f":ref:`{name} <http-schema-{name.lower()}>`"
    return literal(json.dumps(schema))


def _plain(text: Any) -> str:
    """A short OpenAPI text (summary, parameter, answer) as reST: options such as
    ``--max-upload`` become literals, or the double hyphen would print as a dash."""
    return re.sub(r"(?<![`\w])(--[a-z][a-z-]*)", r"``\1``", str(text).strip())


def _operation_lines(op: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    if op.get("summary"):
        lines += [f"*{_plain(op['summary'])}.*", ""]
    if op.get("description"):
        lines += [*str(op["description"]).strip().splitlines(), ""]
    if op.get("security"):
        lines += ["**Authorization**: ``Bearer TOKEN`` when the service runs with "
                  "``--tokens`` (the role needed is named above).", ""]
    params = op.get("parameters") or []
    if params:
        rows = [[literal(p.get("name", "")), p.get("in", ""),
                 "yes" if p.get("required") else "no",
                 literal(json.dumps(p.get("schema", {}))), _plain(p.get("description", ""))]
                for p in params]
        lines += list_table(["parameter", "in", "required", "schema", "meaning"], rows,
                            widths=[14, 8, 8, 30, 40])
    body = op.get("requestBody")
    if body:
        kinds = ", ".join(literal(k) for k in (body.get("content") or {}))
        lines += [f"**Request body**: {body.get('description', '')} {kinds}".strip(), ""]
    responses = op.get("responses") or {}
    if responses:
        rows = []
        for code, r in responses.items():
            r = r if isinstance(r, dict) else {"description": str(r)}
            content = r.get("content") or {}
            bodies = "; ".join(f"{literal(media)} {_schema_text(c.get('schema'))}".strip()
                               for media, c in content.items())
            headers = ", ".join(literal(h) for h in (r.get("headers") or {}))
            rows.append([literal(code), _plain(r.get("description", "")), bodies, headers])
        lines += list_table(["status", "answer", "body", "headers"], rows,
                            widths=[8, 42, 32, 18])
    return lines


def schema_lines(doc: dict[str, Any]) -> list[str]:
    """A section per ``components.schemas`` entry: its properties, types and whether
    each is required."""
    schemas = (doc.get("components") or {}).get("schemas") or {}
    if not schemas:
        return []
    out = ["Schemas", "-------", "",
           "The JSON bodies the routes answer with (``components.schemas`` of "
           "``/openapi.json``).", ""]
    for name, schema in schemas.items():
        out += [f".. _http-schema-{name.lower()}:", "", name, "~" * len(name), ""]
        required = set(schema.get("required") or ())
        rows = [[literal(prop), _schema_text(sub) if "$ref" in sub else
                 literal(json.dumps(sub)), "yes" if prop in required else "no"]
                for prop, sub in (schema.get("properties") or {}).items()]
        out += list_table(["field", "schema", "required"], rows, widths=[25, 60, 15])
    return out


class HttpRoutes(GeneratedDirective):
    """The route table of ``create_app()``."""

    def lines(self) -> list[str]:
        with full_app() as app:
            table = routes(app)
            doc = openapi(app, table)
        paths = doc.get("paths", {})
        out = ["Routes", "------", ""]
        # the endpoint by its module in c3dlazy.server (the full name does not fit the column)
        out += list_table(["method", "path", "endpoint (in ``c3dlazy.server``)"],
                          [[m, literal(p), literal(f"{e.__module__.rsplit('.', 1)[-1]}."
                                                   f"{e.__qualname__}")]
                           for m, p, e in table], widths=[12, 42, 46])
        for method, path, endpoint in table:
            title = f"{method} {path}"
            out += [title, "~" * len(title), ""]
            op = paths.get(path, {}).get(method.lower()) or {}
            body = _operation_lines(op) if op else []
            docstring = inspect.getdoc(endpoint)
            if not body and docstring:
                body = [*docstring.splitlines(), ""]
            described = bool(op.get("description")) if op else bool(docstring)
            if not described and self.config.c3dlazy_http_require_descriptions:
                self.warn(f"route {title} ({endpoint.__qualname__}) has no description: "
                          "give its endpoint a docstring or an OpenAPI operation")
            if not body:
                body = ["*(no description yet: the endpoint has no docstring or OpenAPI "
                        "operation)*", ""]
            out += body
        return out + schema_lines(doc)
