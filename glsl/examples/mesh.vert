#version 450
// The embedding example's opaque mesh (examples/embed/host.rs): coloured
// triangles through the host's view-projection, depth-tested.
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 color;
layout(push_constant) uniform Push { mat4 view_projection; } pc;
layout(location = 0) out vec3 v_color;

void main() {
    gl_Position = pc.view_projection * vec4(position, 1.0);
    v_color = color;
}
