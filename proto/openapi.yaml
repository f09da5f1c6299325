# deformd HTTP API v1: the wire contract (in prose: docs/http.md), as OpenAPI 3.1.
#
# Hand-written; tests/openapi.rs checks it against the crate and the live server.
openapi: 3.1.0
info:
  title: deformd
  version: 0.1.0
  summary: Interactive mesh deformation over HTTP
  description: |
    A client opens a session on a template mesh, moves handles, and gets the
    deformed mesh back as glTF. The sparse system of the session's method is
    factorized once; moving handles only changes right-hand sides.

    Vertex indices in requests are solver indices: one vertex per distinct
    position, in order of first appearance in the file (glTF: meshes, then
    primitives, then vertices, in document order).

    Every failure is `application/problem+json` (RFC 9457). A request that fails
    changes nothing. Authentication is optional: when the server is started with
    `DEFORMD_AUTH_TOKENS`, every `/v1` request needs `Authorization: Bearer TOKEN`.
  license:
    name: MIT OR Apache-2.0
    identifier: MIT OR Apache-2.0
servers:
  - url: http://127.0.0.1:8080
    description: the default bind address
tags:
  - name: operations
    description: health, readiness and metrics
  - name: templates
    description: meshes that sessions are opened on
  - name: sessions
    description: a template, a method, handles and the current deformed mesh
security:
  - {}
  - bearer: []
paths:
  /health:
    get:
      operationId: getHealth
      tags: ["operations"]
      summary: Liveness
      security: []
      responses:
        "200":
          description: The process is alive.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Health"
  /ready:
    get:
      operationId: getReady
      tags: ["operations"]
      summary: Readiness
      description: 200 while serving; 503 while starting or draining (after SIGTERM).
      security: []
      responses:
        "200":
          description: Serving.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Health"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /metrics:
    get:
      operationId: getMetrics
      tags: ["operations"]
      summary: Prometheus metrics
      description: Requests, latency histograms, sessions, factorizations and their bytes, in the Prometheus text format. Aggregates only; no tenant, template or session id. Open unless the server is started with `metrics_auth = true` (`DEFORMD_METRICS_AUTH=true`); then it needs any configured bearer token.
      security:
        - {}
        - bearer: []
      responses:
        "200":
          description: Prometheus text exposition format.
          content:
            text/plain:
              schema:
                type: string
        "401":
          $ref: "#/components/responses/Unauthorized"
  /v1/templates:
    get:
      operationId: listTemplates
      tags: ["templates"]
      summary: List templates
      description: The built-in templates (always present) and the uploaded ones; with authentication on, only the uploads of the caller's token (its tenant).
      responses:
        "200":
          description: Every template.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/TemplateList"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
    post:
      operationId: uploadTemplate
      tags: ["templates"]
      summary: Upload a template
      description: |
        The body is the raw mesh file. GLB, .gltf with embedded (data URI)
        buffers, Wavefront OBJ and OFF are read; `text/plain`,
        `application/octet-stream` and no Content-Type are sniffed, and
        `application/json` is read as a .gltf. Triangles only (polygons are
        fan-triangulated); the vertex count is capped by `limits.max_vertices`.

        A body that sniffs as one mesh format under a Content-Type naming
        another (or no mesh format) is a 415 with `field` `Content-Type`,
        naming the type to use. A GLB whose header or chunk lengths disagree
        with the bytes (sent as text, e.g. `curl -d`) is a 400 that says to
        send it with `--data-binary`. glTF extensions, required or not, are
        kept in every answer, except those that change how geometry is stored
        (`KHR_draco_mesh_compression`, `EXT_meshopt_compression`,
        `KHR_mesh_quantization`): 422 `unsupported-mesh`, `field` pointing
        where the document names it (`/extensionsRequired/0`, ...).

        A glTF that breaks a rule of the format is 422 with `field` a JSON
        pointer into the glTF: `invalid-mesh` for an index count that makes
        no whole triangle (`/accessors/1/count`), sparse indices out of range
        or not strictly increasing (`/accessors/0/sparse/indices`), a node
        hierarchy that is no forest (`/nodes/1/children/0`);
        `unsupported-mesh` for `asset.version` other than 2.x
        (`/asset/version`), `asset.minVersion` above 2.0
        (`/asset/minVersion`) and external buffer URIs (`/buffers/0/uri`),
        which are never read. External image URIs are kept as they are and
        never read or fetched.
      parameters:
        - $ref: "#/components/parameters/TemplateName"
      requestBody:
        required: true
        content:
          model/gltf-binary:
            schema:
              $ref: "#/components/schemas/BinaryMesh"
          model/gltf+json:
            schema:
              $ref: "#/components/schemas/GltfDocument"
            examples:
              tetrahedron:
                summary: a tetrahedron with its buffer embedded as a data URI
                value: {"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0]}],"nodes":[{"mesh":0}],"meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1}]}],"buffers":[{"byteLength":72,"uri":"data:application/octet-stream;base64,AAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAAAAAAAAAAAAIA/AAACAAEAAAABAAMAAAADAAIAAQACAAMA"}],"bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":48,"target":34962},{"buffer":0,"byteOffset":48,"byteLength":24,"target":34963}],"accessors":[{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[0,0,0],"max":[1,1,1]},{"bufferView":1,"componentType":5123,"count":12,"type":"SCALAR"}]}
          model/obj:
            schema:
              $ref: "#/components/schemas/TextMesh"
            examples:
              tetrahedron:
                summary: a tetrahedron (OBJ indices start at 1)
                value: "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
          model/off:
            schema:
              $ref: "#/components/schemas/TextMesh"
            examples:
              tetrahedron:
                summary: the same tetrahedron as OFF
                value: "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n"
      responses:
        "201":
          description: Stored. `Location` names the new template.
          headers:
            Location:
              $ref: "#/components/headers/Location"
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/TemplateSummary"
          links:
            GetTemplate:
              operationId: getTemplate
              parameters:
                id: $response.body#/id
            DeleteTemplate:
              operationId: deleteTemplate
              parameters:
                id: $response.body#/id
            CreateSession:
              operationId: createSession
              requestBody:
                template: $response.body#/id
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "413":
          $ref: "#/components/responses/PayloadTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/UnprocessableContent"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/templates/{id}:
    parameters:
      - $ref: "#/components/parameters/TemplateId"
    get:
      operationId: getTemplate
      tags: ["templates"]
      summary: The template at rest
      description: Negotiated by `Accept` or `?format=`; see the Mesh response.
      parameters:
        - $ref: "#/components/parameters/Format"
      responses:
        "200":
          $ref: "#/components/responses/TemplateMesh"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "406":
          $ref: "#/components/responses/NotAcceptable"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
    delete:
      operationId: deleteTemplate
      tags: ["templates"]
      summary: Delete an uploaded template
      responses:
        "204":
          description: Deleted.
        "401":
          $ref: "#/components/responses/Unauthorized"
        "403":
          $ref: "#/components/responses/Forbidden"
        "404":
          $ref: "#/components/responses/NotFound"
        "409":
          $ref: "#/components/responses/Conflict"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/sessions:
    post:
      operationId: createSession
      tags: ["sessions"]
      summary: Open a session on a template
      description: Builds the method's operators and factorizes the system once.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/SessionCreate"
            examples:
              minimal:
                summary: ARAP with the defaults
                value: {"template": "bar"}
              arap:
                summary: ARAP, 10 iterations, a few anchors
                value: {"template": "bar", "method": "arap", "weights": "cotangent", "iterations": 10, "tolerance": 0.0001, "anchors": {"vertices": [0, 1, 2, 3]}}
              laplacian:
                summary: uniform-weight Laplacian editing
                value: {"template": "bar", "method": "laplacian", "weights": "uniform"}
              lse_roi:
                summary: Laplacian surface editing inside a region of interest
                value: {"template": "bar", "method": "lse", "roi": {"sphere": {"center": [0, 0, 0], "radius": 1000}}, "anchors": {"vertices": [0]}}
              gradient:
                summary: deformation gradients (the method sketch fitting uses by default), the bar's foot anchored
                value: {"template": "bar", "method": "gradient", "anchors": {"box": {"min": [-1, -0.001, -1], "max": [1, 0.001, 1]}}}
      responses:
        "201":
          description: Opened. `Location` names the new session.
          headers:
            Location:
              $ref: "#/components/headers/Location"
            ETag:
              $ref: "#/components/headers/ETag"
            Deformd-Revision:
              $ref: "#/components/headers/Revision"
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/SessionSummary"
          links:
            GetSession:
              operationId: getSession
              parameters:
                id: $response.body#/id
            GetSessionMesh:
              operationId: getSessionMesh
              parameters:
                id: $response.body#/id
            PutHandles:
              operationId: putHandles
              parameters:
                id: $response.body#/id
            AlignSession:
              operationId: alignSession
              parameters:
                id: $response.body#/id
            AddStrokes:
              operationId: addStrokes
              parameters:
                id: $response.body#/id
            DeleteSession:
              operationId: deleteSession
              parameters:
                id: $response.body#/id
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "413":
          $ref: "#/components/responses/PayloadTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/UnprocessableContent"
        "429":
          $ref: "#/components/responses/TooManyRequests"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/sessions/{id}:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      operationId: getSession
      tags: ["sessions"]
      summary: The session's summary
      responses:
        "200":
          description: The session.
          headers:
            ETag:
              $ref: "#/components/headers/ETag"
            Deformd-Revision:
              $ref: "#/components/headers/Revision"
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/SessionSummary"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
    delete:
      operationId: deleteSession
      tags: ["sessions"]
      summary: Close a session
      responses:
        "204":
          description: Closed; its factorization is freed.
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/sessions/{id}/mesh:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    get:
      operationId: getSessionMesh
      tags: ["sessions"]
      summary: The current deformed mesh
      parameters:
        - $ref: "#/components/parameters/Format"
        - $ref: "#/components/parameters/IfNoneMatch"
      responses:
        "200":
          $ref: "#/components/responses/Mesh"
        "304":
          description: '`If-None-Match` names the current revision: the copy the client holds is current.'
          headers:
            ETag:
              $ref: "#/components/headers/ETag"
            Deformd-Revision:
              $ref: "#/components/headers/Revision"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "406":
          $ref: "#/components/responses/NotAcceptable"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/sessions/{id}/handles:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    put:
      operationId: putHandles
      tags: ["sessions"]
      summary: Set the handles and deform
      description: |
        Replaces the whole handle set and answers the deformed mesh. When the
        set of constrained vertices and the weights are unchanged, only the
        right-hand sides are rebuilt (`refactorized: false`); otherwise the
        system is refactorized (`factorize;dur=` in Server-Timing). A new
        factorization that would not fit in the memory the other sessions
        leave answers 503 (Retry-After); one larger than the whole budget
        answers 413 (`factorization-too-large`).

        Idempotent: a set that resolves to the one the current mesh was
        solved for (the same vertices in order, absolute targets, names,
        target forms and weight, however the request spells them) changes
        nothing, also after a restart: no solve, no store write, no new
        revision. The answer is the current mesh with the current ETag and
        Deformd-Revision and `refactorized: false`; Server-Timing has `wait`
        and `encode` only. `If-Match` is checked first (a stale one is 412).
        A different set solves; `arap` starts from the current positions, so
        a sequence A, B, A may end at a slightly different mesh than the
        first A.
      parameters:
        - $ref: "#/components/parameters/Format"
        - $ref: "#/components/parameters/IfMatch"
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/HandlesUpdate"
            examples:
              translate:
                summary: move three vertices by a translation (hard constraints)
                value: {"handles": [{"name": "tip", "vertices": [10, 11, 12], "translation": [0, 0, 0.25]}]}
              transform:
                summary: a column-major 4x4 transform (90 degrees about z) applied to a box of vertices
                value: {"handles": [{"box": {"min": [-1000, -1000, -1000], "max": [1000, 1000, 1000]}, "transform": [0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}]}
              positions:
                summary: absolute positions, one per selected vertex, as soft constraints
                value: {"handles": [{"vertices": [5, 6], "positions": [[0, 0, 1], [0, 0, 2]]}], "weight": 100}
              sphere:
                summary: every vertex near the origin stays put, as a named handle
                value: {"handles": [{"name": "hold", "sphere": {"center": [0, 0, 0], "radius": 1000}, "translation": [0, 0, 0]}], "weight": null}
              clear:
                summary: no handles (the rest shape, up to the anchors)
                value: {"handles": []}
      responses:
        "200":
          $ref: "#/components/responses/Mesh"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "406":
          $ref: "#/components/responses/NotAcceptable"
        "409":
          $ref: "#/components/responses/Conflict"
        "412":
          $ref: "#/components/responses/PreconditionFailed"
        "413":
          $ref: "#/components/responses/PayloadTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/UnprocessableContent"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/sessions/{id}/align:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    post:
      operationId: alignSession
      tags: ["sessions"]
      summary: Similarity alignment of the mesh to sketch correspondences
      description: |
        Fits the similarity `p ↦ s R p + t` (weak-perspective pose, at least 4
        `correspondences`) that brings the corresponded vertices onto their
        sketch points in the view, and applies it to the session: the aligned
        mesh becomes the rest pose that later fits, anchors, selectors and
        handle targets refer to, stored handle targets move with it, and
        repeated alignments compose (`SessionSummary.alignment`). The stored
        sketch constraints are not changed. The answer is the negotiated mesh
        with the alignment's figures (`alignment` in JSON, the
        `Deformd-Alignment*` headers in every format). Refusals name the
        field at fault (`/correspondences` for fewer than 4 pairs,
        `/correspondences/1/vertex` for a vertex out of range, `/view`, ...).
      parameters:
        - $ref: "#/components/parameters/Format"
        - $ref: "#/components/parameters/IfMatch"
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/SketchUpdate"
            examples:
              four_pairs:
                summary: four correspondences on one stroke drawn on the xz plane
                value: {"view": {"type": "plane", "plane": "xz"}, "strokes": [{"points": [[0, 0], [1, 0], [1, 1], [0, 1]], "closed": true}], "correspondences": [{"stroke": 0, "point": [0, 0], "vertex": 0}, {"stroke": 0, "point": [1, 0], "vertex": 1}, {"stroke": 0, "point": [1, 1], "vertex": 2}, {"stroke": 0, "point": [0, 1], "vertex": 3}]}
              corners_xy:
                summary: "the outline of `bar` seen along -z, drawn 1.5 times larger, its four corners tied to non-coplanar corner vertices (the answer: scale 1.5, rms 0)"
                value: {"view": {"type": "plane", "plane": "xy"}, "strokes": [{"points": [[-0.15, 0], [0.15, 0], [0.15, 1.5], [-0.15, 1.5]], "closed": true}], "correspondences": [{"stroke": 0, "point": [-0.15, 0], "vertex": 0}, {"stroke": 0, "point": [0.15, 0], "vertex": 1072}, {"stroke": 0, "point": [0.15, 1.5], "vertex": 661}, {"stroke": 0, "point": [-0.15, 1.5], "vertex": 560}]}
      responses:
        "200":
          $ref: "#/components/responses/AlignedMesh"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "406":
          $ref: "#/components/responses/NotAcceptable"
        "409":
          $ref: "#/components/responses/SketchConflict"
        "412":
          $ref: "#/components/responses/PreconditionFailed"
        "413":
          $ref: "#/components/responses/PayloadTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/SketchUnprocessable"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
  /v1/sessions/{id}/strokes:
    parameters:
      - $ref: "#/components/parameters/SessionId"
    post:
      operationId: addStrokes
      tags: ["sessions"]
      summary: Fit the mesh to sketch strokes
      description: |
        Aligns first (as `align` does) unless `align` is false, then replaces
        the session's stroke constraints with these strokes and
        correspondences and fits the mesh to them with `fit`. `PUT /handles`
        and `/strokes` each replace only their own constraints; both hold in
        the same solve. An empty `strokes` list clears the stroke
        constraints. The answer is the negotiated mesh with the alignment's
        and the fit's figures (`alignment` and `fit` in JSON, the
        `Deformd-Alignment*` and `Deformd-Fit-*` headers in every format).
        A new factorization that would not fit in the memory the other
        sessions leave answers 503 (Retry-After); one larger than the whole
        budget answers 413 (`factorization-too-large`). Refusals name the
        field at fault (`/strokes/2/points/5`, `/correspondences/1/vertex`,
        `/view`, ...).
      parameters:
        - $ref: "#/components/parameters/Format"
        - $ref: "#/components/parameters/IfMatch"
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/SketchUpdate"
            examples:
              bend:
                summary: "the outline of `bar` seen along -z with its top pushed right: aligned on four corners, then fitted by deformation gradients (the defaults), Taubin smoothing"
                value: {"view": {"type": "plane", "plane": "xy"}, "strokes": [{"points": [[-0.1, 0], [0.1, 0], [0.15, 0.5], [0.3, 1], [0.1, 1], [-0.05, 0.5]], "closed": true}], "smoothing": {"lambda": 0.5, "mu": -0.53, "iterations": 10}, "correspondences": [{"stroke": 0, "point": [-0.1, 0], "vertex": 0}, {"stroke": 0, "point": [0.1, 0], "vertex": 1072}, {"stroke": 0, "point": [0.3, 1], "vertex": 661}, {"stroke": 0, "point": [0.1, 1], "vertex": 560}]}
              outline:
                summary: one open stroke along the right side of `bar` on the xy plane, no alignment, the silhouette matched automatically, the thesis' weights
                value: {"view": {"type": "plane", "plane": "xy"}, "strokes": [{"points": [[0.1, 0], [0.11, 0.25], [0.13, 0.5], [0.16, 0.75], [0.2, 1]], "closed": false}], "smoothing": {"lambda": 0.5, "iterations": 2}, "align": false, "fit": "gradient", "alpha": 0.2, "beta": 1.0, "auto_correspond": true}
              camera:
                summary: "a stroke seen by an orthographic camera looking along -z at the middle of `bar` (u = x, v = y - 0.5), no alignment, Laplacian surface editing"
                value: {"view": {"type": "orthographic", "eye": [0, 0.5, 5], "target": [0, 0.5, 0], "up": [0, 1, 0]}, "strokes": [{"points": [[0.1, -0.5], [0.1, 0], [0.2, 0.5]]}], "align": false, "fit": "lse"}
              raw_arap:
                summary: the top edge of `bar` seen along -x (yz plane) lifted at its far end, unsmoothed, fitted as-rigid-as-possible
                value: {"view": {"type": "plane", "plane": "yz"}, "strokes": [{"points": [[1, 0.3], [0.5, 0.15], [0, 0.1]]}], "smoothing": {"iterations": 0}, "align": false, "fit": "arap", "auto_correspond": true}
              align_only:
                summary: "alignment only (`fit: none`): the corners of `bar`'s outline drawn 1.5 times larger; the strokes are stored"
                value: {"view": {"type": "plane", "plane": "xy"}, "strokes": [{"points": [[-0.15, 0], [0.15, 0], [0.15, 1.5], [-0.15, 1.5]], "closed": true}], "correspondences": [{"stroke": 0, "point": [-0.15, 0], "vertex": 0}, {"stroke": 0, "point": [0.15, 0], "vertex": 1072}, {"stroke": 0, "point": [0.15, 1.5], "vertex": 661}, {"stroke": 0, "point": [-0.15, 1.5], "vertex": 560}], "fit": "none"}
              clear:
                summary: no strokes and no alignment (the stroke constraints are cleared)
                value: {"strokes": [], "align": false}
      responses:
        "200":
          $ref: "#/components/responses/FittedMesh"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "406":
          $ref: "#/components/responses/NotAcceptable"
        "409":
          $ref: "#/components/responses/SketchConflict"
        "412":
          $ref: "#/components/responses/PreconditionFailed"
        "413":
          $ref: "#/components/responses/PayloadTooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/SketchUnprocessable"
        "503":
          $ref: "#/components/responses/ServiceUnavailable"
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: Only when the server is started with `DEFORMD_AUTH_TOKENS` (comma-separated tokens, or `sha256:<64 hex>` digests of them); otherwise no authentication. Each token is a tenant that owns the templates it uploads and the sessions it opens; another tenant's are answered 404 like an unknown id. Built-in templates are shared.
  parameters:
    TemplateId:
      name: id
      in: path
      required: true
      description: A built-in name (`bar`, `cylinder`, `sphere`, `plane`, `torus`) or the id of an uploaded template.
      schema:
        type: string
        minLength: 1
      examples:
        builtin:
          value: bar
    SessionId:
      name: id
      in: path
      required: true
      description: The session id, 128 random bits.
      schema:
        type: string
        minLength: 1
    TemplateName:
      name: name
      in: query
      required: false
      description: A display name for the uploaded template.
      schema:
        type: string
      examples:
        tetrahedron:
          value: tetrahedron
    Format:
      name: format
      in: query
      required: false
      description: Overrides `Accept`; `glb` is `model/gltf-binary`, `gltf` is `model/gltf+json`, `json` is `application/json`.
      schema:
        type: string
        enum: ["glb", "gltf", "json"]
    IfMatch:
      name: If-Match
      in: header
      required: false
      description: 'The revision the client last saw, as an entity tag `"3"`, or a list `"2", "3"` that matches when any tag does; `*` matches any. Comparison is strong: a weak tag `W/"3"` never matches. Stale: 412 and nothing changes. Not an entity tag: 400.'
      schema:
        type: string
        pattern: '^(\*|(W/)?"[0-9]{1,18}"(, *(W/)?"[0-9]{1,18}")*)$'
      examples:
        revision:
          value: '"0"'
    IfNoneMatch:
      name: If-None-Match
      in: header
      required: false
      description: 'Entity tags the client holds (`"3"`, `W/"3"`, `*`): the current one answers 304 without a body.'
      schema:
        type: string
  headers:
    ETag:
      description: The revision as a strong entity tag, `"<revision>"` (a session's revision; 0 for a template at rest).
      schema:
        type: string
    Revision:
      description: The session's revision as a bare integer (the same number as the ETag).
      schema:
        type: integer
        minimum: 0
    WWWAuthenticate:
      description: '`Bearer realm="deformd"`'
      schema:
        type: string
    Location:
      description: The path of the created resource.
      schema:
        type: string
    ServerTiming:
      description: 'Milliseconds per phase: `wait;dur=MS`, `factorize;dur=MS` (only when the request refactorized), `solve;dur=MS`, `encode;dur=MS`, `persist;dur=MS`.'
      schema:
        type: string
    RetryAfter:
      description: Seconds after which a retry may succeed.
      schema:
        type: integer
        minimum: 0
    Alignment:
      description: 'The similarity this request applied (`alignment.matrix` of the JSON answer): 16 numbers of a column-major 4x4 matrix, separated by `,` without spaces. Only when the request computed an alignment (not with `align: false`).'
      schema:
        type: array
        items:
          type: number
        minItems: 16
        maxItems: 16
    AlignmentScale:
      description: 'Its scale `s` (`alignment.scale`). Only with `Deformd-Alignment`.'
      schema:
        type: number
        exclusiveMinimum: 0
    AlignmentRms:
      description: 'Root mean square distance, in sketch units, of the aligned corresponded vertices from their sketch points (`alignment.rms`). Only with `Deformd-Alignment`.'
      schema:
        type: number
        minimum: 0
    AlignmentCoplanar:
      description: '`true` when the corresponded vertices are (nearly) coplanar, so the pose is ambiguous (`alignment.coplanar`). Only with `Deformd-Alignment`.'
      schema:
        type: boolean
    FitRms:
      description: 'Root mean square distance, in sketch units, of the stroke samples from the outline of the answer projected in the view (`fit.rms`). On every `/strokes` answer.'
      schema:
        type: number
        minimum: 0
    FitMatched:
      description: 'How many vertices the sketch constrained (`fit.matched`). On every `/strokes` answer.'
      schema:
        type: integer
        minimum: 0
    FitRounds:
      description: 'Correspond-and-deform rounds (`fit.rounds`): deformations solved; 1 without `auto_correspond`, 0 for `fit` none. On every `/strokes` answer.'
      schema:
        type: integer
        minimum: 0
  responses:
    Mesh:
      description: |
        The session's mesh, negotiated by `Accept` (or `?format=`). GLB is the
        default (no `Accept`, `*/*`, `model/*`). For an uploaded glTF it is the
        same asset with new POSITION (min/max correct) and recomputed NORMAL.
      headers:
        ETag:
          $ref: "#/components/headers/ETag"
        Deformd-Revision:
          $ref: "#/components/headers/Revision"
        Server-Timing:
          $ref: "#/components/headers/ServerTiming"
      content:
        model/gltf-binary:
          schema:
            $ref: "#/components/schemas/BinaryMesh"
        model/gltf+json:
          schema:
            $ref: "#/components/schemas/GltfDocument"
        application/json:
          schema:
            $ref: "#/components/schemas/MeshJson"
    AlignedMesh:
      description: |
        The aligned mesh, negotiated like `Mesh`. The JSON answer adds
        `alignment`; every format carries the `Deformd-Alignment*` headers when
        an alignment was computed.
      headers:
        ETag:
          $ref: "#/components/headers/ETag"
        Deformd-Revision:
          $ref: "#/components/headers/Revision"
        Server-Timing:
          $ref: "#/components/headers/ServerTiming"
        Deformd-Alignment:
          $ref: "#/components/headers/Alignment"
        Deformd-Alignment-Scale:
          $ref: "#/components/headers/AlignmentScale"
        Deformd-Alignment-Rms:
          $ref: "#/components/headers/AlignmentRms"
        Deformd-Alignment-Coplanar:
          $ref: "#/components/headers/AlignmentCoplanar"
      content:
        model/gltf-binary:
          schema:
            $ref: "#/components/schemas/BinaryMesh"
        model/gltf+json:
          schema:
            $ref: "#/components/schemas/GltfDocument"
        application/json:
          schema:
            $ref: "#/components/schemas/AlignMeshJson"
    FittedMesh:
      description: |
        The aligned and fitted mesh, negotiated like `Mesh`. The JSON answer
        adds `alignment` and `fit`; every format carries the
        `Deformd-Alignment*` headers when an alignment was computed and the
        `Deformd-Fit-*` headers always.
      headers:
        ETag:
          $ref: "#/components/headers/ETag"
        Deformd-Revision:
          $ref: "#/components/headers/Revision"
        Server-Timing:
          $ref: "#/components/headers/ServerTiming"
        Deformd-Alignment:
          $ref: "#/components/headers/Alignment"
        Deformd-Alignment-Scale:
          $ref: "#/components/headers/AlignmentScale"
        Deformd-Alignment-Rms:
          $ref: "#/components/headers/AlignmentRms"
        Deformd-Alignment-Coplanar:
          $ref: "#/components/headers/AlignmentCoplanar"
        Deformd-Fit-Rms:
          $ref: "#/components/headers/FitRms"
        Deformd-Fit-Matched:
          $ref: "#/components/headers/FitMatched"
        Deformd-Fit-Rounds:
          $ref: "#/components/headers/FitRounds"
      content:
        model/gltf-binary:
          schema:
            $ref: "#/components/schemas/BinaryMesh"
        model/gltf+json:
          schema:
            $ref: "#/components/schemas/GltfDocument"
        application/json:
          schema:
            $ref: "#/components/schemas/StrokesMeshJson"
    TemplateMesh:
      description: The template at rest, negotiated like a session's mesh.
      headers:
        ETag:
          $ref: "#/components/headers/ETag"
        Server-Timing:
          $ref: "#/components/headers/ServerTiming"
      content:
        model/gltf-binary:
          schema:
            $ref: "#/components/schemas/BinaryMesh"
        model/gltf+json:
          schema:
            $ref: "#/components/schemas/GltfDocument"
        application/json:
          schema:
            $ref: "#/components/schemas/TemplateMeshJson"
    BadRequest:
      description: Malformed body (not JSON, an unreadable mesh file; valid JSON of the wrong shape is a 422) or a malformed parameter (`format`, `If-Match`).
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    Unauthorized:
      description: Authentication is configured and the bearer token is missing or wrong.
      headers:
        WWW-Authenticate:
          $ref: "#/components/headers/WWWAuthenticate"
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    Forbidden:
      description: Built-in templates cannot be deleted.
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    NotFound:
      description: No template or session with that id, or one owned by another tenant (the same answer, so ids do not leak).
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    NotAcceptable:
      description: '`Accept` names no media type the server can answer with.'
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    Conflict:
      description: Conflicts with the current state (a template in use by a session; a name taken; a handle on an anchor; a waiting `PUT /handles` superseded by a newer one of the same session, type ending in `superseded`, not applied).
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    PreconditionFailed:
      description: '`If-Match` names a stale revision; nothing changed.'
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    PayloadTooLarge:
      description: The body, the mesh in it, or the factorization the request needs (`factorization-too-large`) is over the configured limits.
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    UnsupportedMediaType:
      description: The body's `Content-Type` is not one this operation reads.
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    UnprocessableContent:
      description: Valid JSON but an invalid request (empty selection, index out of range, unknown field, non-finite numbers, degenerate geometry). `field` or `index` says where.
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    SketchUnprocessable:
      description: 'Valid JSON but an invalid sketch. `field` always names the JSON pointer at fault: `/correspondences` for fewer than 4 pairs with `align` (`too-few-correspondences`), `/correspondences/1/vertex` for a vertex out of range, `/correspondences/0/stroke` for a stroke that does not exist, `/strokes/2/points/5` for a bad point, `/strokes/2/points` for a stroke of zero length, `/view` for a view without a frame, `/smoothing/mu` or `/alpha` for a bad option, and so on.'
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/FieldProblem"
    SketchConflict:
      description: 'The sketch conflicts with the session''s state, for instance a correspondence on a vertex the session holds fixed (an anchor, or a vertex outside the roi); `field` names what is at fault.'
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    TooManyRequests:
      description: Too many open sessions (`sessions.max`).
      headers:
        Retry-After:
          $ref: "#/components/headers/RetryAfter"
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
    ServiceUnavailable:
      description: Starting, draining, over capacity (`busy`, at once when the expected wait for a CPU worker exceeds `cpu.max_wait` or a queue is full), the memory budget used up by busy sessions (`factor-budget`), or the request ran out of time (and changed nothing).
      headers:
        Retry-After:
          $ref: "#/components/headers/RetryAfter"
      content:
        application/problem+json:
          schema:
            $ref: "#/components/schemas/Problem"
  schemas:
    Health:
      type: object
      required: ["status"]
      properties:
        status:
          type: string
          examples: ["ok"]
    Vec3:
      type: array
      items:
        type: number
      minItems: 3
      maxItems: 3
    Vec2:
      type: array
      items:
        type: number
      minItems: 2
      maxItems: 2
    Matrix4:
      description: a 4x4 matrix as 16 numbers in column-major order (the translation is the last four, `[tx, ty, tz, 1]` for an affine map)
      type: array
      items:
        type: number
      minItems: 16
      maxItems: 16
    Bbox:
      type: object
      required: ["min", "max"]
      properties:
        min:
          $ref: "#/components/schemas/Vec3"
        max:
          $ref: "#/components/schemas/Vec3"
    BinaryMesh:
      description: A GLB file (glTF 2.0 binary container).
      type: string
      format: binary
    TextMesh:
      description: The text of an OBJ or OFF file.
      type: string
    GltfDocument:
      description: A glTF 2.0 JSON document with every buffer embedded as a base64 data URI.
      type: object
      required: ["asset"]
      properties:
        asset:
          type: object
          required: ["version"]
          properties:
            version:
              type: string
    TemplateList:
      type: object
      required: ["templates"]
      properties:
        templates:
          type: array
          items:
            $ref: "#/components/schemas/TemplateSummary"
    TemplateSummary:
      type: object
      required: ["id", "name", "builtin", "vertices", "faces", "components", "boundary_loops", "bbox"]
      properties:
        id:
          type: string
        name:
          type: string
        builtin:
          type: boolean
        vertices:
          description: welded (solver) vertices
          type: integer
          minimum: 0
        faces:
          type: integer
          minimum: 0
        components:
          type: integer
          minimum: 0
        boundary_loops:
          type: integer
          minimum: 0
        bbox:
          $ref: "#/components/schemas/Bbox"
    TemplateMeshJson:
      description: The template's solver mesh.
      type: object
      required: ["template", "positions", "triangles"]
      properties:
        template:
          type: string
        positions:
          description: "#V by 3 rest positions of the solver vertices"
          type: array
          items:
            $ref: "#/components/schemas/Vec3"
        triangles:
          description: "#F by 3 solver vertex indices"
          type: array
          items:
            type: array
            items:
              type: integer
              minimum: 0
            minItems: 3
            maxItems: 3
    Selector:
      description: A non-empty set of solver vertices. An empty selection is an error (422).
      oneOf:
        - $ref: "#/components/schemas/VerticesSelector"
        - $ref: "#/components/schemas/SphereSelector"
        - $ref: "#/components/schemas/BoxSelector"
    VerticesSelector:
      type: object
      required: ["vertices"]
      additionalProperties: false
      properties:
        vertices:
          $ref: "#/components/schemas/VertexList"
    SphereSelector:
      type: object
      required: ["sphere"]
      additionalProperties: false
      properties:
        sphere:
          $ref: "#/components/schemas/Sphere"
    BoxSelector:
      type: object
      required: ["box"]
      additionalProperties: false
      properties:
        box:
          $ref: "#/components/schemas/Box"
    VertexList:
      description: solver vertex indices
      type: array
      items:
        type: integer
        minimum: 0
      minItems: 1
    Sphere:
      description: every vertex within `radius` of `center`
      type: object
      required: ["center", "radius"]
      additionalProperties: false
      properties:
        center:
          $ref: "#/components/schemas/Vec3"
        radius:
          type: number
          minimum: 0
    Box:
      description: every vertex with min <= p <= max (per coordinate)
      type: object
      required: ["min", "max"]
      additionalProperties: false
      properties:
        min:
          $ref: "#/components/schemas/Vec3"
        max:
          $ref: "#/components/schemas/Vec3"
    Method:
      type: string
      enum: ["arap", "laplacian", "lse", "gradient"]
    Weights:
      type: string
      enum: ["cotangent", "uniform"]
    FreeParts:
      description: "what a connected part that nothing holds (no anchor, handle, sketch point or vertex outside the roi) does: `follow` moves it rigidly with the held vertices nearest to it, `rest` keeps it at rest"
      type: string
      enum: ["follow", "rest"]
    SessionCreate:
      type: object
      required: ["template"]
      additionalProperties: false
      properties:
        template:
          description: a template id
          type: string
        method:
          $ref: "#/components/schemas/Method"
        weights:
          $ref: "#/components/schemas/Weights"
        iterations:
          description: "arap: maximum local/global iterations (default 10); over `limits.max_iterations` (default 100) answers 422"
          type: integer
          minimum: 1
        tolerance:
          description: "arap: stop when the relative energy change is below this"
          type: number
          minimum: 0
        anchors:
          description: vertices fixed at rest; null or absent for none
          anyOf:
            - $ref: "#/components/schemas/Selector"
            - type: "null"
        roi:
          description: only these vertices move (the others are fixed at rest); null or absent for the whole mesh
          anyOf:
            - $ref: "#/components/schemas/Selector"
            - type: "null"
        free_parts:
          description: "default `follow`"
          $ref: "#/components/schemas/FreeParts"
    HandlesUpdate:
      type: object
      required: ["handles"]
      additionalProperties: false
      properties:
        handles:
          description: the whole handle set; it replaces the previous one
          type: array
          items:
            $ref: "#/components/schemas/Handle"
        weight:
          description: "null or absent: hard constraints (met exactly); a number: soft constraints with that weight"
          type: ["number", "null"]
          exclusiveMinimum: 0
    Handle:
      description: A selector (exactly one of vertices, sphere, box) and exactly one target (translation, transform, positions).
      type: object
      additionalProperties: false
      properties:
        name:
          type: string
        vertices:
          $ref: "#/components/schemas/VertexList"
        sphere:
          $ref: "#/components/schemas/Sphere"
        box:
          $ref: "#/components/schemas/Box"
        translation:
          description: "rest positions + translation"
          $ref: "#/components/schemas/Vec3"
        transform:
          description: a column-major 4x4 matrix applied to the rest positions
          $ref: "#/components/schemas/Matrix4"
        positions:
          description: absolute targets, one per selected vertex, in selection order
          type: array
          items:
            $ref: "#/components/schemas/Vec3"
          minItems: 1
      allOf:
        - oneOf:
            - required: ["vertices"]
            - required: ["sphere"]
            - required: ["box"]
        - oneOf:
            - required: ["translation"]
            - required: ["transform"]
            - required: ["positions"]
    HandleSummary:
      type: object
      required: ["name", "vertices", "target"]
      properties:
        name:
          type: ["string", "null"]
        vertices:
          description: how many solver vertices the handle selects
          type: integer
          minimum: 0
        target:
          description: which target form the handle was given with
          type: string
          enum: ["translation", "transform", "positions"]
    SessionSummary:
      type: object
      required: ["id", "template", "method", "weights", "free_parts", "vertices", "faces", "revision", "handles", "anchors", "alignment", "strokes", "correspondences", "created_at", "updated_at"]
      properties:
        id:
          type: string
        template:
          type: string
        method:
          $ref: "#/components/schemas/Method"
        weights:
          $ref: "#/components/schemas/Weights"
        free_parts:
          $ref: "#/components/schemas/FreeParts"
        vertices:
          type: integer
          minimum: 0
        faces:
          type: integer
          minimum: 0
        revision:
          type: integer
          minimum: 0
        handles:
          type: array
          items:
            $ref: "#/components/schemas/HandleSummary"
        anchors:
          description: how many vertices are anchored
          type: integer
          minimum: 0
        alignment:
          description: "the session's accumulated similarity: every alignment so far, composed, applied to the template's rest positions to give the session's rest pose; the identity at creation"
          $ref: "#/components/schemas/Matrix4"
        strokes:
          description: how many strokes the session keeps as constraints (those of the last `/strokes`); 0 at creation
          type: integer
          minimum: 0
        correspondences:
          description: how many correspondences the session keeps as constraints (those of the last `/strokes`); 0 at creation
          type: integer
          minimum: 0
        created_at:
          description: RFC 3339
          type: string
          format: date-time
        updated_at:
          description: RFC 3339
          type: string
          format: date-time
    MeshJson:
      type: object
      required: ["session", "revision", "refactorized", "positions", "energy", "max_constraint_error", "iterations", "timings_ms"]
      properties:
        session:
          type: string
        revision:
          type: integer
          minimum: 0
        refactorized:
          description: whether this request factorized the system
          type: boolean
        positions:
          description: "#V by 3 positions of the solver vertices, in order"
          type: array
          items:
            $ref: "#/components/schemas/Vec3"
        energy:
          description: the method's energy at the answer; null where it has none
          type: ["number", "null"]
        max_constraint_error:
          description: largest distance of a hard-constrained vertex from its target
          type: number
          minimum: 0
        iterations:
          type: integer
          minimum: 0
        timings_ms:
          description: milliseconds per phase (`factorize`, `solve`, `encode`, ...)
          type: object
          additionalProperties:
            type: number
            minimum: 0
    AlignMeshJson:
      description: The JSON answer of `/align`.
      allOf:
        - $ref: "#/components/schemas/MeshJson"
        - type: object
          required: ["alignment"]
          properties:
            alignment:
              description: what this request's alignment found; null when it computed none (`align` false)
              anyOf:
                - $ref: "#/components/schemas/Alignment"
                - type: "null"
    StrokesMeshJson:
      description: The JSON answer of `/strokes`.
      allOf:
        - $ref: "#/components/schemas/AlignMeshJson"
        - type: object
          required: ["fit"]
          properties:
            fit:
              $ref: "#/components/schemas/FitReport"
    Alignment:
      description: "A similarity alignment (docs/algorithms.md §6.4: the weak-perspective pose `x' = s P R_c X + τ` of the corresponded vertices), as the world-space map `p ↦ s R p + t` applied to the session's rest pose."
      type: object
      required: ["matrix", "scale", "rms", "coplanar"]
      properties:
        matrix:
          description: "`s R` and `t` as a column-major 4x4 matrix; the depth part of `t`, invisible in the sketch, keeps the mesh's centroid at its depth"
          $ref: "#/components/schemas/Matrix4"
        scale:
          description: the scale `s`
          type: number
          exclusiveMinimum: 0
        rms:
          description: root mean square distance, in sketch units, of the aligned corresponded vertices (projected in the view) from their sketch points (snapped to their strokes)
          type: number
          minimum: 0
        coplanar:
          description: the corresponded vertices are (nearly) coplanar, so the pose is ambiguous; the fit then started from the template as it was
          type: boolean
    FitReport:
      description: How the mesh was fitted to the strokes.
      type: object
      required: ["method", "rms", "matched", "rounds"]
      properties:
        method:
          $ref: "#/components/schemas/Fit"
        rms:
          description: root mean square distance, in sketch units, of the stroke samples from the outline of the answer projected in the view; 0 without strokes
          type: number
          minimum: 0
        matched:
          description: how many vertices the sketch constrained (correspondences and matched outline vertices)
          type: integer
          minimum: 0
        rounds:
          description: correspond-and-deform rounds, the deformations solved (docs/algorithms.md §11.3); 1 without `auto_correspond`, 0 for `fit` none
          type: integer
          minimum: 0
    Fit:
      description: "how the aligned mesh is fitted to the strokes: `gradient` deformation gradients (the sketch-fitting thesis, docs/algorithms.md §5), `lse` Laplacian surface editing (§3), `arap` as-rigid-as-possible (§4), each with the sketch's projection constraints (§8); `none` aligns only"
      type: string
      enum: ["gradient", "lse", "arap", "none"]
    View:
      description: "the sketch plane: u, v are the plane's two axes in that order (plane) or right and up (orthographic)"
      default: {"type": "plane", "plane": "xz"}
      oneOf:
        - $ref: "#/components/schemas/PlaneView"
        - $ref: "#/components/schemas/OrthographicView"
    PlaneView:
      description: "drawn on a coordinate plane: `xz` has u = x, v = z, looking along +y (the sketch-fitting thesis' view, the default); `xy` has u = x, v = y, looking along -z; `yz` has u = y, v = z, looking along -x"
      type: object
      required: ["type", "plane"]
      additionalProperties: false
      properties:
        type:
          const: plane
        plane:
          type: string
          enum: ["xz", "xy", "yz"]
    OrthographicView:
      description: "an orthographic camera looking from `eye` to `target`, `up` the upward hint: u to the right, v up, in world units, with the sketch origin at `target`; a view without a frame (`eye` = `target`, or `up` parallel to the view direction) is refused (`/view`)"
      type: object
      required: ["type", "eye", "target", "up"]
      additionalProperties: false
      properties:
        type:
          const: orthographic
        eye:
          $ref: "#/components/schemas/Vec3"
        target:
          $ref: "#/components/schemas/Vec3"
        up:
          $ref: "#/components/schemas/Vec3"
    Stroke:
      description: "One stroke as drawn (docs/algorithms.md §7): resampled by arc length, smoothed, then given outward normals by the counter-clockwise convention."
      type: object
      required: ["points"]
      additionalProperties: false
      properties:
        points:
          description: "[u, v] pairs in sketch coordinates, v up (a front end with y-down screen coordinates flips y before sending); a stroke of zero length is refused (422, `/strokes/i/points`)"
          type: array
          items:
            $ref: "#/components/schemas/Vec2"
          minItems: 2
        closed:
          description: the last point joins the first
          type: boolean
          default: false
    Correspondence:
      description: A sketch point tied to a template vertex.
      type: object
      required: ["stroke", "point", "vertex"]
      additionalProperties: false
      properties:
        stroke:
          description: index into `strokes` (one that does not exist is refused, `/correspondences/k/stroke`)
          type: integer
          minimum: 0
        point:
          description: "[u, v], snapped to the nearest point on that stroke"
          $ref: "#/components/schemas/Vec2"
        vertex:
          description: solver vertex index (out of range is refused, `/correspondences/k/vertex`)
          type: integer
          minimum: 0
    Smoothing:
      description: "Stroke smoothing (thesis eq. 3.1, docs/algorithms.md §7 step 3): `iterations` passes of weight `lambda`; with `mu`, each pass is followed by one of weight `mu` (Taubin's non-shrinking λ|μ smoothing). A field left out keeps its default; the whole object left out is light smoothing (`lambda` 0.5, 5 passes)."
      type: object
      additionalProperties: false
      properties:
        lambda:
          type: number
          minimum: 0
          maximum: 1
          default: 0.5
        iterations:
          description: passes; 0 is no smoothing
          type: integer
          minimum: 0
          maximum: 1000
          default: 2
        mu:
          description: "Taubin's μ (an extension of the contract): negative, with lambda < -mu <= 1 (for instance lambda 0.5, mu -0.53); otherwise refused (`/smoothing/mu`)"
          type: number
          exclusiveMaximum: 0
          minimum: -1
    SketchUpdate:
      description: "The body of `/align` and `/strokes`. With `align` (the default), at least 4 `correspondences` are required (else 422 `too-few-correspondences`, field `/correspondences`)."
      type: object
      required: ["strokes"]
      additionalProperties: false
      properties:
        view:
          $ref: "#/components/schemas/View"
        strokes:
          description: the strokes; on `/strokes` they replace the session's stroke constraints (`[]` clears them)
          type: array
          items:
            $ref: "#/components/schemas/Stroke"
        smoothing:
          $ref: "#/components/schemas/Smoothing"
        correspondences:
          type: array
          items:
            $ref: "#/components/schemas/Correspondence"
          default: []
        align:
          description: similarity alignment first (needs at least 4 correspondences)
          type: boolean
          default: true
        fit:
          $ref: "#/components/schemas/Fit"
          default: gradient
        alpha:
          description: "shape weight α (thesis eq. 4.4; only β / α matters)"
          type: number
          exclusiveMinimum: 0
          default: 0.2
        beta:
          description: "position weight β (thesis eq. 4.4)"
          type: number
          exclusiveMinimum: 0
          default: 1.0
        auto_correspond:
          description: match the template's silhouette to the strokes (docs/algorithms.md §11), in correspond-and-deform rounds
          type: boolean
          default: false
      anyOf:
        - description: no alignment
          required: ["align"]
          properties:
            align:
              const: false
        - description: an alignment, from at least 4 correspondences
          required: ["correspondences"]
          properties:
            correspondences:
              minItems: 4
    Problem:
      description: RFC 9457 problem details.
      type: object
      required: ["type", "title", "status"]
      properties:
        type:
          description: a stable URI reference naming the kind of problem
          type: string
        title:
          type: string
        status:
          type: integer
          minimum: 400
          maximum: 599
        detail:
          type: string
        field:
          description: a JSON pointer (RFC 6901) into the request body at fault, or the name of the header or query parameter at fault (`If-Match`, `format`)
          type: string
        index:
          description: the vertex, handle or stroke index at fault
          type: integer
        instance:
          type: string
    FieldProblem:
      description: A problem that names the request field at fault.
      allOf:
        - $ref: "#/components/schemas/Problem"
        - required: ["field"]
