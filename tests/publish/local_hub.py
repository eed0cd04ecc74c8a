"""A local stand-in for the Hugging Face Hub's HTTP API: the routes ``HfApi.create_repo``,
``create_branch``, ``repo_info``, ``upload_folder``, ``list_repo_refs``, ``create_tag`` and
``delete_tag`` call (found by running ``skelpipe push``
against it and logging every request it did not know), served by the stdlib's ``http.server``
in a thread. The real ``huggingface_hub`` client talks to it through ``HF_ENDPOINT``.

Every file is answered ``uploadMode: regular`` at preupload, so its bytes travel base64 in the
commit's NDJSON body (the real Hub sends large and binary files to its Xet storage instead, which
this server does not implement). Each branch keeps its files (path -> bytes); preupload reports a
stored file's git blob id, which is how the client skips files already committed.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import json
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, unquote, urlsplit

TOKEN = "dummy"
REPO = r"(?P<repo>[^/]+/[^/]+)"
REV = r"(?P<rev>[^/]+)"


def git_blob_id(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@dataclass
class Repo:
    private: bool
    branches: dict[str, dict[str, bytes]] = field(default_factory=lambda: {"main": {}})
    heads: dict[str, str] = field(default_factory=lambda: {"main": hashlib.sha1(b"initial").hexdigest()})
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Commit:
    """One commit request: its branch, summary, added and deleted paths, and the status answered."""

    repo: str
    branch: str
    summary: str
    added: tuple[str, ...]
    deleted: tuple[str, ...]
    status: int


class Failure(Exception):
    def __init__(self, status: int, message: str, code: str | None = None):
        super().__init__(message)
        self.status, self.message, self.code = status, message, code


class LocalHub:
    """``with LocalHub() as hub``: serving on ``hub.endpoint`` until the block ends.

    repos: repo id -> :class:`Repo`; commits: every commit request (failed ones too); requests:
    ``METHOD path status`` of every request; unknown: the requests of routes it does not serve.
    fail_commit: called with each commit (before it is applied); a (status, message) it returns is
    the answer instead, and the commit is not applied (to break an upload off)."""

    def __init__(self) -> None:
        self.repos: dict[str, Repo] = {}
        self.commits: list[Commit] = []
        self.requests: list[str] = []
        self.unknown: list[str] = []
        self.fail_commit: Callable[[Commit], tuple[int, str] | None] | None = None
        self._lock = threading.Lock()
        self._routes = [
            ("GET", r"/api/agent-harnesses", self._agent_harnesses),   # the client's user-agent detection
            ("POST", r"/api/repos/create", self._create_repo),
            ("POST", r"/api/validate-yaml", self._validate_yaml),
            ("POST", rf"/api/datasets/{REPO}/branch/{REV}", self._create_branch),
            ("GET", rf"/api/datasets/{REPO}/revision/{REV}", self._revision),
            ("GET", rf"/api/datasets/{REPO}/tree/{REV}(?P<sub>/.*)?", self._tree),
            ("POST", rf"/api/datasets/{REPO}/preupload/{REV}", self._preupload),
            ("POST", rf"/api/datasets/{REPO}/commit/{REV}", self._commit),
            ("GET", rf"/api/datasets/{REPO}/refs", self._refs),
            ("POST", rf"/api/datasets/{REPO}/tag/{REV}", self._create_tag),
            ("DELETE", rf"/api/datasets/{REPO}/tag/(?P<tag>[^/]+)", self._delete_tag),
        ]
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(self))
        self.endpoint = f"http://127.0.0.1:{self._server.server_address[1]}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    def __enter__(self) -> LocalHub:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._server.shutdown()
        self._server.server_close()

    def files(self, repo: str, branch: str = "main") -> dict[str, bytes]:
        """The files of ``branch`` of ``repo``: path -> bytes."""
        return dict(self.repos[repo].branches[branch])

    def answer(self, method: str, url: str, headers: dict[str, str], body: bytes) -> tuple[int, object, dict]:
        """(status, JSON body, extra headers) of one request."""
        parts = urlsplit(url)
        query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
        for verb, pattern, handler in self._routes:
            found = re.fullmatch(pattern, parts.path)
            if verb == method and found:
                break
        else:
            self.unknown.append(f"{method} {parts.path}")
            return 404, {"error": f"local hub: no route {method} {parts.path}"}, {}
        if handler != self._agent_harnesses and headers.get("authorization") != f"Bearer {TOKEN}":
            return 401, {"error": "Invalid credentials in Authorization header"}, {}
        args = {k: unquote(v) for k, v in found.groupdict().items() if v is not None}
        try:
            with self._lock:
                status, obj = handler(query, body, **args)
        except Failure as exc:
            extra = {"X-Error-Code": exc.code, "X-Error-Message": exc.message} if exc.code else {}
            return exc.status, {"error": exc.message}, extra
        return status, obj, {}

    # ---- the routes ----------------------------------------------------------------------
    def _repo(self, repo: str, rev: str | None = None) -> Repo:
        if repo not in self.repos:
            raise Failure(404, "Repository not found", "RepoNotFound")
        if rev is not None and rev not in self.repos[repo].branches:
            raise Failure(404, f"Invalid rev id: {rev}", "RevisionNotFound")
        return self.repos[repo]

    def _agent_harnesses(self, query, body):
        return 200, {"standardEnvVars": [], "harnesses": {}}

    def _create_repo(self, query, body):
        req = json.loads(body)
        assert req.get("type") == "dataset", req
        repo = f"{req['organization']}/{req['name']}"
        if repo in self.repos:
            return 409, {"error": "You already created this dataset repo", "url": f"{self.endpoint}/datasets/{repo}"}
        self.repos[repo] = Repo(private=req.get("visibility", "private" if req.get("private") else None) == "private")
        return 200, {"url": f"{self.endpoint}/datasets/{repo}", "name": repo}

    def _validate_yaml(self, query, body):
        assert json.loads(body)["repoType"] == "dataset"
        return 200, {"errors": [], "warnings": []}

    def _create_branch(self, query, body, repo, rev):
        r = self._repo(repo)
        if rev in r.branches:
            return 409, {"error": f"Reference already exists: refs/heads/{rev}"}
        start = json.loads(body or b"{}").get("startingPoint") or "main"
        r.branches[rev], r.heads[rev] = dict(r.branches[start]), r.heads[start]
        return 200, {}

    def _revision(self, query, body, repo, rev):
        r = self._repo(repo, rev)
        return 200, {"id": repo, "sha": r.heads[rev], "private": r.private,
                     "siblings": [{"rfilename": p} for p in sorted(r.branches[rev])]}

    def _tree(self, query, body, repo, rev, sub="/"):
        files = self._repo(repo, rev).branches[rev]
        prefix = sub.strip("/")
        return 200, [{"type": "file", "path": p, "oid": git_blob_id(d), "size": len(d)}
                     for p, d in sorted(files.items()) if not prefix or p.startswith(prefix + "/")]

    def _preupload(self, query, body, repo, rev):
        files = self._repo(repo, rev).branches[rev]
        out = []
        for f in json.loads(body)["files"]:
            entry = {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False}
            if f["path"] in files:
                entry["oid"] = git_blob_id(files[f["path"]])
            out.append(entry)
        return 200, {"files": out, "commitOid": self.repos[repo].heads[rev]}

    def _commit(self, query, body, repo, rev):
        r = self._repo(repo, rev)
        header, added, deleted = {}, {}, []
        for line in body.splitlines():
            item = json.loads(line)
            if item["key"] == "header":
                header = item["value"]
            elif item["key"] == "file":
                assert item["value"]["encoding"] == "base64", item["value"]
                added[item["value"]["path"]] = base64.b64decode(item["value"]["content"])
            elif item["key"] in ("deletedFile", "deletedFolder"):
                deleted.append(item["value"]["path"])
            else:
                raise Failure(400, f"local hub: commit operation {item['key']!r} is not served")
        commit = Commit(repo, rev, header.get("summary", ""), tuple(added), tuple(deleted), 200)
        failure = self.fail_commit(commit) if self.fail_commit else None
        if failure:
            self.commits.append(dataclasses.replace(commit, status=failure[0]))
            raise Failure(*failure)
        self.commits.append(commit)
        tree = r.branches[rev]
        for path in deleted:
            for p in [p for p in tree if p == path or p.startswith(path.rstrip("/") + "/")]:
                del tree[p]
        tree.update(added)
        r.heads[rev] = hashlib.sha1((r.heads[rev] + json.dumps(sorted(tree))).encode()
                                    + b"".join(tree[p] for p in sorted(tree))).hexdigest()
        return 200, {"commitUrl": f"{self.endpoint}/datasets/{repo}/commit/{r.heads[rev]}",
                     "commitOid": r.heads[rev], "pullRequestUrl": None}


    def _refs(self, query, body, repo):
        r = self._repo(repo)
        return 200, {"branches": [{"name": b, "ref": f"refs/heads/{b}", "targetCommit": sha} for b, sha in r.heads.items()],
                     "tags": [{"name": t, "ref": f"refs/tags/{t}", "targetCommit": sha} for t, sha in r.tags.items()],
                     "converts": [], "pullRequests": []}

    def _create_tag(self, query, body, repo, rev):
        r = self._repo(repo, rev)
        tag = json.loads(body)["tag"]
        if tag in r.tags:
            return 409, {"error": f"Tag {tag} already exists"}
        r.tags[tag] = r.heads[rev]
        return 200, {}

    def _delete_tag(self, query, body, repo, tag):
        r = self._repo(repo)
        if tag not in r.tags:
            raise Failure(404, f"Invalid rev id: {tag}", "RevisionNotFound")
        del r.tags[tag]
        return 200, {}


def _handler(hub: LocalHub) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def _serve(self) -> None:
            length = int(self.headers.get("content-length") or 0)
            body = self.rfile.read(length) if length else b""
            headers = {k.lower(): v for k, v in self.headers.items()}
            try:
                status, obj, extra = hub.answer(self.command, self.path, headers, body)
            except Exception as exc:  # a bug of this server: a 500 naming it, never a hang
                status, obj, extra = 500, {"error": f"local hub: {exc.__class__.__name__}: {exc}"}, {}
            data = json.dumps(obj).encode()
            hub.requests.append(f"{self.command} {urlsplit(self.path).path} {status}")
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            for k, v in extra.items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(data)

        do_GET = do_POST = do_PUT = do_DELETE = _serve

        def log_message(self, *args) -> None:  # quiet
            pass

    return Handler
